import numpy as np, itertools
g=9.81
M=np.array([0.0597,0.1325]); K=np.array([2.56e-5,4.06e-5]); DD=np.array([2.0e-3,1.8e-3])
th0=np.deg2rad(40.0)
d0=np.sqrt(K*np.sin(th0)**2/(M*g))-DD          # setpoint gaps
WIN=3.5e-3
lo=d0-WIN; hi=d0.copy()                          # z window (lo,hi)
tol=dict(m=0.01,k=0.05,dd=0.05,th=0.01)
def vertices(scale=1.0):
    out=[]
    for s in itertools.product((-1,1),repeat=7):
        m=M*(1+scale*tol['m']*np.array(s[0:2])); k=K*(1+scale*tol['k']*np.array(s[2:4]))
        dd=DD*(1+scale*tol['dd']*np.array(s[4:6])); dth=scale*tol['th']*th0*s[6]
        out.append(dict(s=s,m=m,k=k,dd=dd,dth=dth))
    return out
def force(r,z,thm):   # thm = magnet angle
    d=d0-z
    return r['k']*np.sin(thm)**2/(r['dd']+d)**2
def equil(r,thm):
    d=np.sqrt(r['k']*np.sin(thm)**2/(r['m']*g))-r['dd']
    return d0-d   # z_e
def linearise(r,z,thm,h=1e-7,ht=1e-6):
    """numerical derivatives: zdd_j ~ f0_j + a_j (z_j - z_j*) + b_j (thm - thm*)"""
    f0=force(r,z,thm)/r['m']-g
    a=np.array([(force(r,z+h*np.eye(2)[j],thm)[j]-force(r,z-h*np.eye(2)[j],thm)[j])/(2*h)/r['m'][j] for j in range(2)])
    b=(force(r,z,thm+ht)-force(r,z,thm-ht))/(2*ht)/r['m']
    return f0,a,b
