import sys,pickle; from ba import *
obs=load(); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fr=np.unique(obs['frame']); cnt=np.bincount(obs['frame']); fr=fr[cnt[fr]>=24][::step]
pb=Problem(obs,fr,'free',[],verbose=False); pb.run()
ev=evaluate(pb); print('Q1 raw check rot',ev['rot_rms_deg'],'res',ev['res_rms'])
r=pb.resid(); e=np.linalg.norm(r,axis=1)
print('corner err percentiles 50/90/99/99.9/max',np.percentile(e,[50,90,99,99.9,100]))
fr_rms=np.sqrt(np.bincount(pb.fi,e**2)/np.bincount(pb.fi)); print('per-frame RMS percentiles 50/90/99/max',np.percentile(fr_rms,[50,90,99,100]))
# residual vs image radius
uv=pb.kp; rad=np.hypot(uv[:,0]-367,uv[:,1]-248)
for a,b in [(0,100),(100,200),(200,300),(300,500)]:
    m=(rad>=a)&(rad<b); 
    # radial component of residual
    ur=(uv[m]-[367,248])/np.maximum(rad[m,None],1); print(f'radius {a}-{b}px n={m.sum()} rms={np.sqrt(np.mean(r[m]**2)):.3f} mean radial res={np.mean(np.sum(r[m]*ur,1)):+.3f}')
# mean viewing direction per tag in tag frame: vector tag->camera
Rcw=pb.Rc; tcw=pb.tc; camc=-np.einsum('fji,fj->fi',Rcw,tcw)  # camera centre in world
vd=np.zeros((36,3)); n=np.zeros(36)
key=np.unique(pb.fi*100+pb.tag)
for kk in key:
    f,t=kk//100,kk%100; v=pb.Rt[t].T@(camc[f]-pb.tt[t]); v/=np.linalg.norm(v); vd[t]+=v; n[t]+=1
vd/=n[:,None]
print('mean viewing dir x component (tag->cam, tag frame)'); print(grid6(vd[:,0]))
print('mean viewing dir y component'); print(grid6(vd[:,1]))
print('n obs per tag'); print(grid6(n,'{:6.0f}'))
print('rot err x'); print(grid6(ev['rv'][:,0])); print('rot err y'); print(grid6(ev['rv'][:,1]))
print('corr(rot_x, view_y)=',np.corrcoef(ev['rv'][:,0],vd[:,1])[0,1],' corr(rot_y, view_x)=',np.corrcoef(ev['rv'][:,1],vd[:,0])[0,1])
