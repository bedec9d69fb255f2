"""python3 extra.py : (a) camera roll w.r.t. board, (b) intrinsics comparison after best-fit camera rotation,
(c) given intrinsics with fy rescaled by the board anisotropy"""
import pickle; from ba import *; from scipy.optimize import least_squares
obs0=load(); obsb=bias_correct(obs0); fspeed=np.load('frame_speed.npy')
fr_all=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr_all=fr_all[cnt[fr_all]>=24]
pb=Problem(obsb,fr_all[::2],'board',[],verbose=False); pb.run()
ang=np.degrees(np.arctan2(pb.Rc[:,1,0],pb.Rc[:,0,0])); print('(a) angle of board x-axis in the camera x-y plane (deg): percentiles 5/25/50/75/95',np.round(np.percentile(ang,[5,25,50,75,95]),1))
R=pickle.load(open('results_step2.pkl','rb')); L=pickle.load(open('results_slow200.pkl','rb'))
x,y=np.meshgrid(np.linspace(-1.2,1.2,241),np.linspace(-0.9,0.9,181)); X=np.stack([x.ravel(),y.ravel(),np.ones(x.size)],1)
def proj(k,X): return distort(X[:,0]/X[:,2],X[:,1]/X[:,2],k)
uv0=proj(K0,X); ins=(uv0[:,0]>=0)&(uv0[:,0]<752)&(uv0[:,1]>=0)&(uv0[:,1]<480)
sets=[('given',K0),('Q2 free-map K8',R['Q2_free8_bias']['k']),('Q2 free-map K9',R['Q2_free9_bias']['k']),('Q3 board K8',R['Q3_board8_bias']['k']),('Q3 board K9',R['Q3_board9_bias']['k']),
      ('slow free-map K9',L['L5_K9_bias022']['k']),('slow free-map K9+ay',L['L6_K9_bias022_ay']['k']),('slow board K9',L['L11_board_K9_bias022']['k']),('slow board K9+ay',L['L12_board_K9_bias022_ay']['k'])]
occ=np.zeros((30,47)); np.add.at(occ,((obs0['kp'][:,1]//16).astype(int).clip(0,29),(obs0['kp'][:,0]//16).astype(int).clip(0,46)),1); occ=occ>=20
print('fraction of 16x16 cells with >=20 detections: %.2f'%occ.mean())
print('(b) [restricted to 16x16 px cells with >=20 detections] RMS / max pixel difference over the image after best-fit camera rotation (rays of set A rotated, projected with set B); row=A col=B')
names=[s[0] for s in sets]; print(' '*22+''.join(f'{n[:13]:>14s}' for n in names))
for na,ka in sets:
    row=''
    for nb,kb in sets:
        uva=proj(ka,X); m=(uva[:,0]>=0)&(uva[:,0]<752)&(uva[:,1]>=0)&(uva[:,1]<480)
        m[m]&=occ[(uva[m,1]//16).astype(int),(uva[m,0]//16).astype(int)]
        f=lambda w: (proj(kb,X[m]@expso3(w)[0].T)-uva[m]).ravel()
        s=least_squares(f,np.zeros(3)); d=np.linalg.norm(s.fun.reshape(-1,2),axis=1); row+=f'{np.sqrt(np.mean(d**2)):6.2f}/{d.max():6.2f}  '
    print(f'{na[:22]:22s}'+row)
import sys
if len(sys.argv)>1: sys.exit()
# (c)
for thr,lab in [(1e9,'all frames'),(200,'slow<200')]:
    ff=fr_all[fspeed[fr_all]<thr]; ff=ff[::max(1,int(np.ceil(len(ff)/720)))]
    for fyv in [K0[1],K0[1]/0.99718]:
        k=K0.copy(); k[1]=fyv; p=Problem(obsb,ff,'free',[],kinit=k,verbose=False); p.run(); ev=evaluate(p)
        print(f"(c) {lab:10s} fixed given K with fy={fyv:.3f}: res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.2f} rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)}")
