import numpy as np
from scipy.signal import place_poles
from scipy.integrate import solve_ivp
from rig import *
def Xvals(r,mode='servo'):
    if mode=='servo': thm=th0+r['dth']          # equilibrium at servo angle theta0
    ze=equil(r,thm)
    f0,a,b=linearise(r,ze,thm)
    x0=-ze                                      # start z=0 at rest
    X=np.zeros(2)
    for i in range(2):
        j=1-i
        X[i]=ze[i]+a[j]*(x0[i]-b[i]/b[j]*x0[j])/(a[j]-a[i])
    return X,ze,a,b,thm
def beyond(X): return (X<=lo)|(X>=hi)
def ratio(X):   # X relative to room on the side it lies
    return np.where(X<0,X/lo,X/hi)
# ---- numeric check on one vertex
V=vertices()
r=V[0]
X,ze,a,b,thm=Xvals(r)
A=np.zeros((4,4)); A[0,1]=A[2,3]=1; A[1,0]=a[0]; A[3,2]=a[1]
B=np.array([[0],[b[0]],[0],[b[1]]])
Kf=place_poles(A,B,[-20,-25,-30,-35]).gain_matrix
Acl=A-B@Kf
x0=np.array([-ze[0],0,-ze[1],0])
p=np.sqrt(a)
def rhs(t,y):
    x=y[:4]; dx=Acl@x
    # accumulate weighted integrals: for ball i, weight p_j e^{-p_j t} on z_i = x_i + ze_i
    w=[p[1]*np.exp(-p[1]*t)*(x[0]+ze[0]), p[0]*np.exp(-p[0]*t)*(x[2]+ze[1])]
    return np.concatenate([dx,w])
sol=solve_ivp(rhs,[0,5],np.concatenate([x0,[0,0]]),rtol=1e-11,atol=1e-14)
print('vertex',r['s'],'ze',ze,'a',a,'b',b)
print('numerical weighted avg',sol.y[4:,-1],' formula X',X, ' final state',sol.y[:4,-1])
# nonlinear-ish check: same feedback on nonlinear rig, theta = thm - K x
def rhsNL(t,y):
    z=y[[0,2]]; v=y[[1,3]]
    x=np.array([z[0]-ze[0],v[0],z[1]-ze[1],v[1]])
    th=thm-(Kf@x)[0]
    acc=force(r,z,th)/r['m']-g
    w=[p[1]*np.exp(-p[1]*t)*z[0], p[0]*np.exp(-p[0]*t)*z[1]]
    return [v[0],acc[0],v[1],acc[1],*w]
sol2=solve_ivp(rhsNL,[0,5],[0,0,0,0,0,0],rtol=1e-11,atol=1e-14)
print('nonlinear closed loop weighted avg',sol2.y[4:,-1],'min z',sol2.y[0].min(),sol2.y[2].min())
# ---- all vertices
def count(scale,mode='servo'):
    n=0;worst=None;wr=0
    for r in vertices(scale):
        X,*_=Xvals(r,mode)
        rr=ratio(X)
        if beyond(X).any(): n+=1
        if rr.max()>wr: wr=rr.max(); worst=(r,X,rr)
    return n,worst
n,(rw,Xw,rrw)=count(1.0)
print('room lo',lo,'hi',hi)
print('count beyond',n,'/128; worst',rw['s'],'m',rw['m'],'k',rw['k'],'dd',rw['dd'],'dth',rw['dth'],'X',Xw,'ratio',rrw)
lo_s,hi_s=0.0,1.0
for _ in range(40):
    mid=(lo_s+hi_s)/2
    if count(mid)[0]==0: lo_s=mid
    else: hi_s=mid
print('max scale with zero impossible',lo_s)
