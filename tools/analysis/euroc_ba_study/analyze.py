"""python3 analyze.py : Q5 grids, intrinsics correlation, pixel-level comparison of intrinsics sets"""
import pickle; from ba import *
R=pickle.load(open('results_step2.pkl','rb')); E=pickle.load(open('results_ext_step2.pkl','rb'))
C=pickle.load(open('results_cam_step2.pkl','rb')); L=pickle.load(open('results_slow200.pkl','rb'))
def grids(name,r):
    print(f'\n### {name}: rot RMS {r["rot_rms_deg"]:.3f} deg; mean error vector (x,y,z) = {np.round(r["rv"].mean(0),3)} deg')
    print('rotation error about board X (deg); rows printed top (ids 30-35) to bottom (ids 0-5), columns left->right = board x')
    print(grid6(r['rv'][:,0])); print('rotation error about board Y (deg)'); print(grid6(r['rv'][:,1]))
for nm,r in [('Q1_fixed_bias (best Q1)',R['Q1_fixed_bias']),('Q1_fixed_raw',R['Q1_fixed_raw']),('Q2_free9_bias (best Q2, all frames)',R['Q2_free9_bias']),
             ('Q2_free8_bias',R['Q2_free8_bias']),('L5_K9_bias022 (Q2 on slow frames <200 px/s)',L['L5_K9_bias022']),('L1_fixedK_bias022 (Q1 on slow frames)',L['L1_fixedK_bias022'])]:
    grids(nm,r)
def corr(name,r,names):
    c=r['corr']; fi=r['free']; nm=[names[i] for i in fi]
    print(f'\n### correlation matrix of intrinsics, {name} (formal sd: '+' '.join(f'{n}={s:.2g}' for n,s in zip(nm,r['sd']))+')')
    print('      '+' '.join(f'{n:>6s}' for n in nm))
    for i,n in enumerate(nm): print(f'{n:>6s}'+' '.join(f'{c[i,j]:+6.3f}' for j in range(len(nm))))
    print('condition number of correlation matrix: %.3g'%np.linalg.cond(c))
    if 'sd_tag_rot_deg' in r: print('mean formal sd of tag rotation (x,y,z) deg:',np.round(r['sd_tag_rot_deg'],4),' tag position (mm):',np.round(r['sd_tag_pos_mm'],4))
for nm,r in [('Q2_free8_bias',R['Q2_free8_bias']),('Q2_free9_bias',R['Q2_free9_bias']),('Q3_board9_bias',R['Q3_board9_bias']),('L5_K9_bias022 slow',L['L5_K9_bias022'])]:
    corr(nm,r,INAMES)
# pixel-level comparison: same rays projected with two intrinsics sets
x,y=np.meshgrid(np.linspace(-1.2,1.2,481),np.linspace(-0.9,0.9,361)); x=x.ravel(); y=y.ravel()
uv0=distort(x,y,K0); inside=(uv0[:,0]>=0)&(uv0[:,0]<752)&(uv0[:,1]>=0)&(uv0[:,1]<480)
obs=load(); occ=np.zeros((30,47),bool); occ[(obs['kp'][:,1]//16).astype(int).clip(0,29),(obs['kp'][:,0]//16).astype(int).clip(0,46)]=True
cov=inside&occ[(uv0[:,1]//16).astype(int).clip(0,29),(uv0[:,0]//16).astype(int).clip(0,46)]
print('\n### projection difference vs GIVEN intrinsics for identical rays (px): RMS / max over whole image | RMS / max over the image cells (16x16) that contain detections')
sets=[('Q2 free-map K8 (bias-corr)',R['Q2_free8_bias']['k']),('Q2 free-map K9 (bias-corr)',R['Q2_free9_bias']['k']),
      ('Q3 board K8 (bias-corr)',R['Q3_board8_bias']['k']),('Q3 board K9 (bias-corr)',R['Q3_board9_bias']['k']),
      ('slow<200 free-map K9 (bias-corr)',L['L5_K9_bias022']['k']),('slow<200 board K9 (bias-corr)',L['L11_board_K9_bias022']['k'])]
for nm,k in sets:
    d=np.linalg.norm(distort(x,y,k)-uv0,axis=1); print(f'  {nm:36s} {np.sqrt(np.mean(d[inside]**2)):6.2f} / {d[inside].max():6.2f} | {np.sqrt(np.mean(d[cov]**2)):6.2f} / {d[cov].max():6.2f}')
print('### pairwise: free-map K9 vs board K9 (all frames):')
d=np.linalg.norm(distort(x,y,R['Q2_free9_bias']['k'])-distort(x,y,R['Q3_board9_bias']['k']),axis=1); print(f'  {np.sqrt(np.mean(d[inside]**2)):.2f} / {d[inside].max():.2f} | {np.sqrt(np.mean(d[cov]**2)):.2f} / {d[cov].max():.2f}')
print('fraction of image covered by detection cells: %.2f'%(cov.sum()/inside.sum()))
