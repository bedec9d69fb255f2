"""per-observation image velocity (px/s) of each corner from the same corner in adjacent raw frames"""
import numpy as np, os
from load import load, OUT
def velocities(obs,cache=os.path.join(OUT, 'vel.npy')):
    if os.path.exists(cache): return np.load(cache)
    ts=obs['ts']; nf=obs['frame'].max()+2; tsf=np.zeros(nf,np.int64); tsf[obs['frame']]=ts
    key=obs['frame']*1000+obs['tag']*4+obs['ci']; lut={k:i for i,k in enumerate(key)}
    vel=np.full((len(key),2),np.nan)
    for i,k in enumerate(key):
        f=k//1000; c=k%1000; j0=lut.get((f-1)*1000+c); j1=lut.get((f+1)*1000+c)
        if j0 is not None and j1 is not None: vel[i]=(obs['kp'][j1]-obs['kp'][j0])/((tsf[f+1]-tsf[f-1])*1e-9)
        elif j1 is not None: vel[i]=(obs['kp'][j1]-obs['kp'][i])/((tsf[f+1]-tsf[f])*1e-9)
        elif j0 is not None: vel[i]=(obs['kp'][i]-obs['kp'][j0])/((tsf[f]-tsf[f-1])*1e-9)
    np.save(cache,vel); return vel
if __name__=='__main__':
    o=load(); v=velocities(o); print(np.isnan(v[:,0]).mean(), np.nanpercentile(np.linalg.norm(v,axis=1),[50,90,99]))
