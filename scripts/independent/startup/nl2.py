import numpy as np, json, time, sys, warnings
import scipy.sparse as sp
from scipy.optimize import linprog
from rig import *
from partB import lin_model, solve_lp, D, dt, N, UMAX, TH_LO, TH_HI
Dinv=np.linalg.inv(D); NSUB=10
def make_f(r,alpha):
    thm_e=th0+r['dth']; ze=equil(r,thm_e); f0,a,b=linearise(r,ze,thm_e)
    def f(x,u):
        z=x[...,[0,2]]; th=x[...,4]+r['dth']
        gap=np.maximum((r['dd']+d0)-z,2e-4)
        accn=r['k']*np.sin(th)[...,None]**2/gap**2/r['m']-g
        accl=f0+a*(z-ze)+b*(th[...,None]-thm_e)
        acc=alpha*accn+(1-alpha)*accl
        return np.stack([x[...,1],acc[...,0],x[...,3],acc[...,1],u],-1)
    return f
def step(f,x,u):
    h=dt/NSUB
    for _ in range(NSUB):
        k1=f(x,u);k2=f(x+h/2*k1,u);k3=f(x+h/2*k2,u);k4=f(x+h*k3,u)
        x=x+h/6*(k1+2*k2+2*k3+k4)
    return x
def rho_of(X):
    z=X[1:,[0,2]]; return np.max(np.where(z>=0,z/hi,z/lo))
def jac(f,X,U):
    Xs=X@D.T; eps=1e-6; n=len(U)
    A=np.zeros((n,5,5))
    for i in range(5):
        e=np.zeros(5); e[i]=eps
        A[:,:,i]=(step(f,(Xs+e)@Dinv.T,U)-step(f,(Xs-e)@Dinv.T,U))@D.T/(2*eps)
    B=(step(f,X,U+eps*UMAX)-step(f,X,U-eps*UMAX))@D.T/(2*eps)
    return A,B
# variable layout: dX_1..dX_N (N*5) | dU (N, scaled by UMAX) | rho | Sp (N*5) | Sm (N*5)
nX=N*5; iU=nX; iR=nX+N; iSp=iR+1; iSm=iSp+nX; nv=iSm+nX
def lp_step(f,X,U,tr,lam):
    F=step(f,X[:-1],U); A,B=jac(f,X[:-1],U)
    Xs=X@D.T; Fs=F@D.T
    rows=[];cols=[];vals=[]
    # eq: dX_{k+1} - A_k dX_k - B_k dU_k - Sp_k + Sm_k = Fs_k - Xs_{k+1}
    for k in range(N):
        for i in range(5):
            row=k*5+i
            rows.append(row);cols.append(k*5+i);vals.append(1.0)
            if k>0:
                for jx in range(5):
                    rows.append(row);cols.append((k-1)*5+jx);vals.append(-A[k,i,jx])
            rows.append(row);cols.append(iU+k);vals.append(-B[k,i])
            rows.append(row);cols.append(iSp+row);vals.append(-1.0)
            rows.append(row);cols.append(iSm+row);vals.append(1.0)
    Aeq=sp.csr_matrix((vals,(rows,cols)),shape=(nX,nv)); beq=(Fs-Xs[1:]).ravel()
    # ineq: z_k <= rho*hi ; -z_k <= -rho*lo   (scaled mm)
    rows=[];cols=[];vals=[];b=[]
    rr=0
    for k in range(N):
        for j,iz in enumerate([0,2]):
            rows+= [rr,rr]; cols+=[k*5+iz,iR]; vals+=[1.0,-hi[j]*1e3]; b.append(-Xs[k+1,iz]); rr+=1
            rows+= [rr,rr]; cols+=[k*5+iz,iR]; vals+=[-1.0,lo[j]*1e3]; b.append(Xs[k+1,iz]); rr+=1
    Aub=sp.csr_matrix((vals,(rows,cols)),shape=(rr,nv))
    bounds=[]
    zsc=tr*2.0   # trust on z in mm
    for k in range(N):
        for i in range(5):
            if i==4: bounds.append((TH_LO-Xs[k+1,4],TH_HI-Xs[k+1,4]))
            elif i in (0,2): bounds.append((-zsc,zsc))
            else: bounds.append((None,None))
    Us=U/UMAX
    for k in range(N): bounds.append((max(-1-Us[k],-tr),min(1-Us[k],tr)))
    bounds.append((0,None)); bounds+= [(0,None)]*(2*nX)
    c=np.zeros(nv); c[iR]=1; c[iSp:]=lam
    res=linprog(c,A_ub=Aub,b_ub=b,A_eq=Aeq,b_eq=beq,bounds=bounds,method='highs')
    if res.status!=0: return None
    x=res.x
    dX=np.vstack([np.zeros(5),x[:nX].reshape(N,5)])
    return X+dX@Dinv.T, U+x[iU:iU+N]*UMAX, res.fun
def merit(f,X,U,lam):
    dfc=(step(f,X[:-1],U)-X[1:])@D.T
    return rho_of(X)+lam*np.abs(dfc).sum(), np.abs(dfc).max()
def scp(f,X,U,iters=30,lam=1e4,tr=0.5,tol=1e-6):
    m,_=merit(f,X,U,lam)
    for it in range(iters):
        out=lp_step(f,X,U,tr,lam)
        if out is None: tr/=2; continue
        Xn,Un,pred=out; mn,_=merit(f,Xn,Un,lam)
        if mn<=m-0.1*(m-pred):
            dec=m-mn; X,U,m=Xn,Un,mn; tr=min(tr*2,1.0)
            if dec<tol: break
        else: tr/=3
        if tr<1e-5: break
    return X,U,rho_of(X),merit(f,X,U,lam)[1]
def run(idx,alphas=(0,0.25,0.5,0.75,1.0),iters=15):
    V=vertices(); r=V[idx]; x0=np.array([0,0,0,0,th0]); t0=time.time()
    Ad,Bd,cd=lin_model(r); rl,Ul,Xl,st=solve_lp(Ad,Bd,cd,x0,solver='HIGHS')
    if Ul is None: return dict(idx=idx,s=r['s'],rho_lin=None)
    X=Xl.copy(); X[:,0]=np.clip(X[:,0],3*lo[0],3*hi[0]); X[:,2]=np.clip(X[:,2],3*lo[1],3*hi[1]); X[:,[1,3]]=np.clip(X[:,[1,3]],-2,2); U=Ul.copy()
    hist=[]
    for al in alphas:
        f=make_f(r,al); X,U,rh,dm=scp(f,X,U,iters=iters)
        hist.append((al,round(float(rh),4),float(dm)))
    return dict(idx=idx,s=r['s'],rho_lin=float(rl),rho_NL=float(rh),defect=float(dm),hist=hist,
                theta_range=(float(X[:,4].min()),float(X[:,4].max())),time=round(time.time()-t0,1))
if __name__=='__main__':
    res=[]
    for a in sys.argv[1:]:
        res.append(run(int(a))); print(res[-1],flush=True)
    json.dump(res,open('nl2_%s.json'%'_'.join(sys.argv[1:]),'w'))
