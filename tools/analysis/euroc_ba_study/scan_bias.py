"""python3 scan_bias.py STEP MODEL(radial|edge) KSET(fixed|K9)"""
import sys; from ba import *
obs0=load(); step=int(sys.argv[1]); model=sys.argv[2]; kset=sys.argv[3]
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[cnt[fr]>=24][::step]
fi=[] if kset=='fixed' else list(range(9))
for b in [0.0,0.2,0.4,0.6,0.8,1.0]:
    k=K0.copy(); k[BX]=k[BY]=b
    pb=Problem(obs0,fr,'free',fi,kinit=k,verbose=False,biasmodel=model); pb.run(maxit=100); ev=evaluate(pb)
    print(f"{model} {kset} b={b:.2f} cost={pb.cost():.1f} res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.2f}mm rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)} meanrot={np.round(ev['rv'].mean(0),3)}",flush=True)
# free b
k=K0.copy(); pb=Problem(obs0,fr,'free',fi+[BX,BY],kinit=k,verbose=False,biasmodel=model); pb.run(maxit=150); ev=evaluate(pb)
print(f"{model} {kset} b FREE bx,by={pb.k[BX]:.3f},{pb.k[BY]:.3f} cost={pb.cost():.1f} res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.2f}mm rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)}",flush=True)
