"""python3 run_slow.py : BA variants on the slow-motion subset (median corner image speed < THR px/s), per-tag grids"""
import sys,time,pickle; from ba import *; from vel import velocities
obs0=load(); obs0['vel']=velocities(obs0); THR=float(sys.argv[1]) if len(sys.argv)>1 else 200
fspeed=np.load(os.path.join(OUT, 'frame_speed.npy'))
fr_all=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr_all=fr_all[cnt[fr_all]>=24]
ff=fr_all[fspeed[fr_all]<THR]; ff=ff[::max(1,len(ff)//700)]
obsb=bias_correct(obs0); obsb['vel']=obs0['vel']; out={}
def do(name,obs,fr,mode,fi,kinit=K0,cam='radtan'):
    t=time.time(); pb=Problem(obs,fr,mode,fi,kinit=kinit,verbose=False,cam=cam); pb.run(maxit=200)
    rec=dict(k=pb.k.copy(),free=fi,mode=mode,cam=cam,F=pb.F,N=pb.N,res_rms=np.sqrt(np.mean(pb.resid()**2)),cost=pb.cost(),time=time.time()-t,term=pb.term)
    if mode=='free': rec.update(evaluate(pb)); rec['Rt']=pb.Rt.copy(); rec['tt']=pb.tt.copy()
    sd=[]
    if fi:
        sd=formal_sd(pb,rec,mode)
    out[name]=rec; names=(INAMES_KB+INAMES[8:]) if cam=='kb' else INAMES
    msg=f"{name:30s} F={pb.F} res_rms={rec['res_rms']:.4f}"
    if mode=='free': msg+=f" pos={rec['pos_rms_mm']:.2f}mm xyz={np.round(rec['pos_rms_xyz_mm'],2)} rot={rec['rot_rms_deg']:.3f}deg xyz={np.round(rec['rot_rms_xyz_deg'],3)} mean rot err={np.round(rec['rv'].mean(0),3)}"
    print(msg+"\n    "+' '.join(f"{names[i]}={pb.k[i]:.6g}(sd {s:.2g})" for i,s in zip(fi,sd))+f" [{rec['time']:.0f}s, {pb.niter} it, {pb.term}]",flush=True)
    pickle.dump(out,open(os.path.join(OUT, f'results_slow{int(THR)}.pkl'),'wb'))
I8=list(range(8)); I9=list(range(9)); B=[BX,BY]
print('frames with median corner speed <',THR,'px/s:',len(fr_all[fspeed[fr_all]<THR]),' used:',len(ff))
do('L0_fixedK_raw',obs0,ff,'free',[])
do('L1_fixedK_bias022',obsb,ff,'free',[])
do('L1p_fixedK_bias022_shift+0.5',shift(obsb,0.5),ff,'free',[])
do('L1m_fixedK_bias022_shift-0.5',shift(obsb,-0.5),ff,'free',[])
do('L2_K8_raw',obs0,ff,'free',I8)
do('L3_K8_bias022',obsb,ff,'free',I8)
do('L4_K9_raw',obs0,ff,'free',I9)
do('L5_K9_bias022',obsb,ff,'free',I9)
do('L6_K9_bias022_ay',obsb,ff,'free',I9+[AY])
do('L7_K9_bias022_k4',obsb,ff,'free',I9+[9])
do('L8_kb4_bias022',obsb,ff,'free',I8,cam='kb',kinit=kb_from_radtan(K0))
do('L9_K9_b_edgeblur',obs0,ff,'free',I9+B+[23])
do('L10_board_K8_bias022',obsb,ff,'board',I8)
do('L11_board_K9_bias022',obsb,ff,'board',I9)
do('L12_board_K9_bias022_ay',obsb,ff,'board',I9+[AY])
