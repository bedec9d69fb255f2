"""python3 run_blur.py STEP : motion-blur models and speed-threshold subsets"""
import sys,time,pickle; from ba import *; from vel import velocities
obs0=load(); obs0['vel']=velocities(obs0); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fspeed=np.load(os.path.join(OUT, 'frame_speed.npy'))
fr_all=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr_all=fr_all[cnt[fr_all]>=24]
obsb=bias_correct(obs0); obsb['vel']=obs0['vel']; out={}
def do(name,obs,fr,mode,fi,kinit=K0):
    t=time.time(); pb=Problem(obs,fr,mode,fi,kinit=kinit,verbose=False); pb.run(maxit=200)
    rec=dict(k=pb.k.copy(),free=fi,mode=mode,F=pb.F,N=pb.N,res_rms=np.sqrt(np.mean(pb.resid()**2)),cost=pb.cost(),time=time.time()-t)
    if mode=='free': rec.update(evaluate(pb)); rec['Rt']=pb.Rt.copy(); rec['tt']=pb.tt.copy()
    sd=[]
    if fi:
        sd=formal_sd(pb,rec,mode)
    out[name]=rec
    msg=f"{name:30s} F={pb.F} res_rms={rec['res_rms']:.4f}"
    if mode=='free': msg+=f" pos={rec['pos_rms_mm']:.2f}mm xyz={np.round(rec['pos_rms_xyz_mm'],2)} rot={rec['rot_rms_deg']:.3f}deg xyz={np.round(rec['rot_rms_xyz_deg'],3)}"
    print(msg+"\n    "+' '.join(f"{INAMES[i]}={pb.k[i]:.6g}(sd {s:.2g})" for i,s in zip(fi,sd))+f" [{rec['time']:.0f}s, {pb.niter} it, {pb.term}]",flush=True)
    pickle.dump(out,open(os.path.join(OUT, f'results_blur_step{step}.pkl'),'wb'))
    return pb
I9=list(range(9)); I8=list(range(8)); B=[BX,BY]; fr=fr_all[::step]
do('B1_K9_b_edgeblur',obs0,fr,'free',I9+B+[23])
do('B2_K9_b_edgeblur_g',obs0,fr,'free',I9+B+[22,23])
do('B3_fixedK_b_edgeblur',obs0,fr,'free',B+[23])
do('B4_board_K9_b_edgeblur',obs0,fr,'board',I9+B+[23])
for thr in [50,100,150,200,300]:
    ff=fr_all[fspeed[fr_all]<thr]; ff=ff[::max(1,len(ff)//700)]
    do(f'S_speed<{thr}_fixedK_bias022',obsb,ff,'free',[])
    do(f'S_speed<{thr}_K8_bias022',obsb,ff,'free',I8)
    do(f'S_speed<{thr}_K9_bias022',obsb,ff,'free',I9)
    do(f'S_speed<{thr}_K9_b',obs0,ff,'free',I9+B)
    do(f'S_speed<{thr}_board_K9_b',obs0,ff,'board',I9+B)
