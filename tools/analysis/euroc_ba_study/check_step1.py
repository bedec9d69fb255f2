"""python3 check_step1.py : Q1 (bias-corrected) and Q2 K9 (bias-corrected) with ALL frames (no subsampling)"""
from ba import *
obs=bias_correct(load()); fr=np.unique(obs['frame']); cnt=np.bincount(obs['frame']); fr=fr[cnt[fr]>=24]
for lab,fi in [('Q1 fixedK',[]),('Q2 K9',list(range(9)))]:
    pb=Problem(obs,fr,'free',fi,verbose=False); pb.run(maxit=200); ev=evaluate(pb)
    print(f"ALL FRAMES {lab}: F={pb.F} N={pb.N} res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.2f}mm rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)} k={np.round(pb.k[:9],5)} [{pb.niter} it, {pb.term}]",flush=True)
