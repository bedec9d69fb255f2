"""python3 run_cam.py STEP : free-map self-calibration with richer camera models (data bias-corrected 0.22 px)"""
import sys,time,pickle; from ba import *
obs0=load(); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[cnt[fr]>=24][::step]
obsb=bias_correct(obs0); out={}
def do(name,obs,mode,fi,cam='radtan',kinit=K0):
    t=time.time(); pb=Problem(obs,fr,mode,fi,kinit=kinit,verbose=False,cam=cam); pb.run(maxit=200)
    rec=dict(k=pb.k.copy(),free=fi,cam=cam,res_rms=np.sqrt(np.mean(pb.resid()**2)),cost=pb.cost(),time=time.time()-t)
    if mode=='free': rec.update(evaluate(pb)); rec['Rt']=pb.Rt.copy(); rec['tt']=pb.tt.copy()
    C,sig2=pb.covariance(); nt=pb.ntagpar(); Ck=C[nt:,nt:]; sd=np.sqrt(np.diag(Ck)); rec['sd']=sd; rec['corr']=Ck/np.outer(sd,sd)
    out[name]=rec; names=(INAMES_KB+INAMES[8:]) if cam=="kb" else INAMES
    msg=f"{name:24s} res_rms={rec['res_rms']:.4f} cost={rec['cost']:.1f}"
    if mode=='free': msg+=f" pos={rec['pos_rms_mm']:.2f}mm rot={rec['rot_rms_deg']:.3f}deg xyz={np.round(rec['rot_rms_xyz_deg'],3)}"
    print(msg+"\n    "+' '.join(f"{names[i]}={pb.k[i]:.6g}(sd {s:.2g})" for i,s in zip(fi,sd))+f" [{rec['time']:.0f}s, {pb.niter} it, {pb.term}]",flush=True)
    pickle.dump(out,open(os.path.join(OUT, f'results_cam_step{step}.pkl'),'wb'))
I9=list(range(9))
do('C1_radtan_k4',obsb,'free',I9+[9])
do('C2_rational_k1-6',obsb,'free',I9+[9,10,11])
do('C3_radtan_k3_prism',obsb,'free',I9+[16,17,18,19])
do('C4_kb4',obsb,'free',list(range(8)),cam='kb',kinit=kb_from_radtan(K0))
do('C5_kb4_board',obsb,'board',list(range(8)),cam='kb',kinit=kb_from_radtan(K0))
do('C6_kb4_board_ay',obsb,'board',list(range(8))+[AY],cam='kb',kinit=kb_from_radtan(K0))
