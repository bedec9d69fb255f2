"""python3 run_rs.py STEP : motion models (rolling shutter line delay, time offset, speed-dependent bias)"""
import sys,time,pickle; from ba import *; from vel import velocities
obs0=load(); obs0['vel']=velocities(obs0); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[cnt[fr]>=24][::step]
obsb=bias_correct(obs0); obsb['vel']=obs0['vel']; out={}
def do(name,obs,mode,fi,kinit=K0,cam='radtan'):
    t=time.time(); pb=Problem(obs,fr,mode,fi,kinit=kinit,verbose=False,cam=cam); pb.run(maxit=200)
    rec=dict(k=pb.k.copy(),free=fi,mode=mode,res_rms=np.sqrt(np.mean(pb.resid()**2)),cost=pb.cost(),time=time.time()-t)
    if mode=='free': rec.update(evaluate(pb)); rec['Rt']=pb.Rt.copy(); rec['tt']=pb.tt.copy()
    if fi:
        sd=formal_sd(pb,rec,mode)
    else: sd=[]
    out[name]=rec; names=INAMES_KB+['']*12+INAMES[20:] if cam=='kb' else INAMES
    msg=f"{name:26s} res_rms={rec['res_rms']:.4f} cost={rec['cost']:.1f}"
    if mode=='free': msg+=f" pos={rec['pos_rms_mm']:.2f}mm xyz={np.round(rec['pos_rms_xyz_mm'],2)} rot={rec['rot_rms_deg']:.3f}deg xyz={np.round(rec['rot_rms_xyz_deg'],3)}"
    print(msg+"\n    "+' '.join(f"{names[i]}={pb.k[i]:.6g}(sd {s:.2g})" for i,s in zip(fi,sd))+f" [{rec['time']:.0f}s, {pb.niter} it, {pb.term}]",flush=True)
    pickle.dump(out,open(os.path.join(OUT, f'results_rs_step{step}.pkl'),'wb'))
    return pb
I9=list(range(9)); B=[BX,BY]
do('R0_fixedK_bias022',obsb,'free',[])
do('R1_fixedK_bias022_rs',obsb,'free',[20])
do('R2_K9_bias022_rs',obsb,'free',I9+[20])
do('R3_K9_b_rs',obs0,'free',I9+B+[20])
do('R4_K9_b_rs_dt',obs0,'free',I9+B+[20,21])
do('R5_K9_b_rs_g',obs0,'free',I9+B+[20,22])
do('R6_K9_b_rs_g_h',obs0,'free',I9+B+[20,22,23])
do('R7_board_K9_b_rs',obs0,'board',I9+B+[20])
do('R8_board_K9_b_rs_ay',obs0,'board',I9+B+[20,AY])
