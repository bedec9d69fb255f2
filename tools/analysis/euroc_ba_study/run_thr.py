"""python3 run_thr.py : speed-threshold scan for the best free-map models (fixed K / K9 free, +- tag aspect ay), data bias-corrected 0.22 px"""
import sys,time,pickle; from ba import *
obs0=load(); fspeed=np.load(os.path.join(OUT, 'frame_speed.npy'))
fr_all=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr_all=fr_all[cnt[fr_all]>=24]
obsb=bias_correct(obs0); G=grid_centre(np.arange(36)); out={}
for thr in [100,150,200,300,400,1e9]:
    ff=fr_all[fspeed[fr_all]<thr]; ff=ff[::max(1,int(np.ceil(len(ff)/720)))]
    for lab,fi in [('fixedK',[]),('fixedK+ay',[AY]),('K9',list(range(9))),('K9+ay',list(range(9))+[AY])]:
        pb=Problem(obsb,ff,'free',fi,verbose=False); pb.run(maxit=200); ev=evaluate(pb)
        ay=pb.k[AY]
        # position RMS against a grid whose y pitch is scaled by the estimated aspect (tests anisotropic print)
        Gs=G*np.array([1,ay,1]); Ra,ta=kabsch(pb.tt,Gs); prs=1e3*np.sqrt(np.mean(np.sum((pb.tt@Ra.T+ta-Gs)**2,1)))
        out[(thr,lab)]=dict(ev=ev,k=pb.k.copy(),F=pb.F)
        print(f"speed<{thr:>6.0f} {lab:10s} F={pb.F:4d} res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.2f}mm (vs y-scaled grid {prs:.2f}) rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)} ay={ay:.5f} [{pb.niter} it, {pb.term}]",flush=True)
pickle.dump(out,open(os.path.join(OUT, 'results_thr.pkl'),'wb'))
