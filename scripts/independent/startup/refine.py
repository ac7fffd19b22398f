import sys, numpy as np
import nl2
from nl2 import *
for idx in map(int,sys.argv[1:]):
    V=vertices(); r=V[idx]; x0=np.array([0,0,0,0,th0])
    Ad,Bd,cd=lin_model(r); rl,Ul,Xl,st=solve_lp(Ad,Bd,cd,x0,solver='HIGHS')
    X=Xl.copy(); X[:,0]=np.clip(X[:,0],3*lo[0],3*hi[0]); X[:,2]=np.clip(X[:,2],3*lo[1],3*hi[1]); X[:,[1,3]]=np.clip(X[:,[1,3]],-2,2); U=Ul.copy()
    for al in np.linspace(0,1,9):
        f=make_f(r,al); X,U,rh,dm=scp(f,X,U,iters=12)
    for lam in [1e5,1e6]:
        X,U,rh,dm=scp(f,X,U,iters=15,lam=lam,tr=0.05)
    z=X[:,[0,2]]
    print(idx,r['s'],'rho_lin %.4f'%rl,'rho_NL %.4f'%rh,'max defect(scaled) %.2e'%dm,'z1 [%.3e,%.3e] z2 [%.3e,%.3e]'%(z[:,0].min(),z[:,0].max(),z[:,1].min(),z[:,1].max()),'theta [%.3f,%.3f]'%(X[:,4].min(),X[:,4].max()),'max|u| %.2f'%np.abs(U).max(),flush=True)
    np.save('traj_%d.npy'%idx,np.column_stack([X[1:],U]))
