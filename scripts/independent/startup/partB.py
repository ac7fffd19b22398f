import numpy as np, cvxpy as cp, time, json, sys
from scipy.linalg import expm
from rig import *
dt=1e-3; N=300; UMAX=180*2*np.pi/60; TH_LO,TH_HI=0.0,np.pi/2
D=np.diag([1e3,1e1,1e3,1e1,1.0])   # scaling: z in mm, v in 0.1 m/s, theta rad
def lin_model(r):
    thm_e=th0+r['dth']; ze=equil(r,thm_e); f0,a,b=linearise(r,ze,thm_e)
    Ac=np.zeros((7,7))
    Ac[0,1]=Ac[2,3]=1
    for j,(iz,iv) in enumerate([(0,1),(2,3)]):
        Ac[iv,iz]=a[j]; Ac[iv,4]=b[j]
        Ac[iv,5]=f0[j]-a[j]*ze[j]+b[j]*(r['dth']-thm_e)
    Ac[4,6]=1
    E=expm(Ac*dt)
    return E[:5,:5],E[:5,6],E[:5,5]    # A, B(input), c(affine)
def solve_lp(Ad,Bd,cd,x0,solver='HIGHS',fix_rho=None):
    As=D@Ad@np.linalg.inv(D); Bs=D@Bd*UMAX; cs=D@cd
    X=cp.Variable((N+1,5)); U=cp.Variable(N); rho=cp.Variable()
    cons=[X[0]==D@x0, X[1:].T==As@X[:-1].T+cp.reshape(Bs,(5,1),order='C')@cp.reshape(U,(1,N),order='C')+np.outer(cs,np.ones(N)),
          cp.abs(U)<=1, X[1:,4]>=TH_LO, X[1:,4]<=TH_HI]
    for j,iz in enumerate([0,2]):
        cons+=[X[1:,iz]<=rho*hi[j]*1e3, X[1:,iz]>=rho*lo[j]*1e3]
    pr=cp.Problem(cp.Minimize(rho),cons); pr.solve(solver=solver)
    Xv=None if X.value is None else (np.linalg.inv(D)@X.value.T).T
    return rho.value,(None if U.value is None else U.value*UMAX),Xv,pr.status
if __name__=='__main__':
    out={}
    t0=time.time()
    x0=np.array([0,0,0,0,th0])
    for idx,r in enumerate(vertices()):
        Ad,Bd,cd=lin_model(r)
        rho,U,X,st=solve_lp(Ad,Bd,cd,x0,solver='CLARABEL')
        try: rh,_,_,st2=solve_lp(Ad,Bd,cd,x0,solver='HIGHS')
        except Exception as e: rh,st2=None,'fail'
        out[idx]=dict(s=r['s'],rho=float(rho) if rho is not None else None,status=st,rho_highs=None if rh is None else float(rh),st_h=st2)
    print('time',time.time()-t0)
    rhos=np.array([out[i]['rho'] for i in out])
    print('n rho>=1:',(rhos>=1).sum(),' n rho<1:',(rhos<1).sum(), 'statuses',set(o['status'] for o in out.values()))
    srt=np.sort(rhos); print('rho values near 1:',srt[(srt>0.9)&(srt<1.1)])
    d=[abs(o['rho']-o['rho_highs']) for o in out.values() if o['rho_highs'] is not None]; print('highs solved',len(d),'max diff',max(d) if d else None)
    json.dump(out,open('partB_lin.json','w'),indent=0)
