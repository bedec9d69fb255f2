import glob, os, numpy as np
import warnings; warnings.filterwarnings('ignore', message='loadtxt: input contained no data')
D=os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../../../shared/data/euroc_imu_april/cam0')
OUT=os.environ.get('BA_STUDY_OUT', '/tmp/ba_study'); os.makedirs(OUT, exist_ok=True)
def load(cache=None):
    cache = cache or os.path.join(OUT, 'obs.npz')
    if os.path.exists(cache):
        z=np.load(cache); return {k:z[k] for k in z.files}
    fs=sorted(glob.glob(D+'/*.csv'))
    rows=[]
    for fi,f in enumerate(fs):
        a=np.loadtxt(f,delimiter=',',skiprows=1,ndmin=2)
        if a.size==0: continue
        a=np.hstack([np.full((len(a),1),fi),a]); rows.append(a)
    a=np.vstack(rows)
    d=dict(frame=a[:,0].astype(int), ts=a[:,1].astype(np.int64), kp=a[:,6:8], p=a[:,8:11], tag=a[:,11].astype(int), ci=a[:,12].astype(int),
           meta=a[0,2:6])
    np.savez(cache,**d); return d
if __name__=='__main__':
    d=load()
    print(d['meta'], len(d['kp']), np.unique(d['frame']).size)
    # check board layout
    for t in [0,1,6,35]:
        m=(d['tag']==t)
        for c in range(4):
            print(t,c,np.unique(d['p'][m&(d['ci']==c)],axis=0))
    # all 4 corners per (frame,tag)?
    key=d['frame']*100+d['tag']; u,cnt=np.unique(key,return_counts=True); print('corners per tag-detection',np.unique(cnt,return_counts=True))
