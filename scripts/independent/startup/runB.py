from partB import *
import warnings; warnings.filterwarnings('ignore')
x0=np.array([0,0,0,0,th0]); out=[]
t0=time.time()
for idx,r in enumerate(vertices()):
    Ad,Bd,cd=lin_model(r); res={}
    for s in ['HIGHS','CLARABEL']:
        try: rho,U,X,st=solve_lp(Ad,Bd,cd,x0,solver=s); res[s]=(None if rho is None else float(rho))
        except Exception as e: res[s]=None
    out.append(dict(idx=idx,s=r['s'],**res))
print('time',time.time()-t0)
H=np.array([o['HIGHS'] if o['HIGHS'] is not None else np.nan for o in out]); C=np.array([o['CLARABEL'] if o['CLARABEL'] is not None else np.nan for o in out])
print('HIGHS: n>=1',np.sum(H>=1),'n<1',np.sum(H<1),'nan',np.isnan(H).sum())
print('CLARABEL: n>=1',np.sum(C>=1),'n<1',np.sum(C<1),'nan',np.isnan(C).sum())
print('disagree verdicts',[ (o['idx'],o['HIGHS'],o['CLARABEL']) for o in out if o['HIGHS'] is not None and o['CLARABEL'] is not None and (o['HIGHS']>=1)!=(o['CLARABEL']>=1)])
v=np.sort(H[~np.isnan(H)]); print('sorted rho (HIGHS) <5:',np.round(v[v<5],4))
json.dump(out,open('partB_lin.json','w'))
