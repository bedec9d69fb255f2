"""python3 motion.py : per-frame image speed of the corners (px/s, from the same corner in adjacent raw frames),
its relation to residuals, and the tag-rotation error when the BA uses only slow / only fast frames."""
import sys; from ba import *
obs0=load(); ts=obs0['ts']
nf=obs0['frame'].max()+1; tsf=np.zeros(nf,np.int64); tsf[obs0['frame']]=ts
key=obs0['frame']*1000+obs0['tag']*4+obs0['ci']; lut={k:i for i,k in enumerate(key)}
speed=np.full(len(key),np.nan)
for i,k in enumerate(key):
    f=k//1000; c=k%1000; j0=lut.get((f-1)*1000+c); j1=lut.get((f+1)*1000+c)
    if j0 is not None and j1 is not None: speed[i]=np.linalg.norm(obs0['kp'][j1]-obs0['kp'][j0])/((tsf[f+1]-tsf[f-1])*1e-9)
fspeed=np.array([np.nanmedian(speed[obs0['frame']==f]) if np.any(obs0['frame']==f) else np.nan for f in range(nf)])
np.save(os.path.join(OUT, 'frame_speed.npy'),fspeed)
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[(cnt[fr]>=24)&np.isfinite(fspeed[fr])]
print('median corner image speed per frame (px/s): percentiles 10/25/50/75/90:',np.round(np.percentile(fspeed[fr],[10,25,50,75,90]),1))
t=(tsf[fr]-tsf[fr[0]])*1e-9
for a in range(0,72,6):
    m=(t>=a)&(t<a+6); print(f'  t={a:2d}-{a+6:2d}s  frames={m.sum():3d} median speed={np.median(fspeed[fr[m]]) if m.any() else np.nan:7.1f} px/s')
obsb=bias_correct(obs0)
q=np.percentile(fspeed[fr],[33.3,66.7])
sets={'slow (<%.0f px/s)'%q[0]:fr[fspeed[fr]<q[0]],'medium':fr[(fspeed[fr]>=q[0])&(fspeed[fr]<q[1])],'fast (>%.0f px/s)'%q[1]:fr[fspeed[fr]>=q[1]],
      'first half (time)':fr[t<t.max()/2],'second half (time)':fr[t>=t.max()/2]}
for fi,lab in [([],'fixed K'),(list(range(9)),'K9 free')]:
    for nm,ff in sets.items():
        ff=ff[::1] if len(ff)<500 else ff[::2]
        pb=Problem(obsb,ff,'free',fi,verbose=False); pb.run(maxit=150); ev=evaluate(pb)
        print(f"{lab:8s} {nm:22s} F={pb.F} res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.2f}mm rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)}"+(' k='+' '.join(f'{x:.5g}' for x in pb.k[:9]) if fi else ''),flush=True)
