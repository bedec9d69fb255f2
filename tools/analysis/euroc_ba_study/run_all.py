"""python3 run_all.py STEP  -> results_stepSTEP.npz + printed tables"""
import sys,time,json,pickle; from ba import *
obs0=load(); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[cnt[fr]>=24][::step]
def scale_fit(pb):
    G=grid_centre(np.arange(36)); A=pb.tt-pb.tt.mean(0); B=G-G.mean(0); R,_=kabsch(pb.tt,G)
    return np.sum((A@R.T)*B)/np.sum(A*A)
out={}
def do(name,obs,mode,fi,kinit=K0):
    t=time.time(); pb=Problem(obs,fr,mode,fi,kinit=kinit,verbose=False); pb.run(maxit=100)
    rec=dict(k=pb.k.copy(),free=fi,mode=mode,F=pb.F,N=pb.N,time=time.time()-t)
    if mode=='free':
        ev=evaluate(pb); rec.update(ev); rec['scale']=scale_fit(pb); rec['Rt']=pb.Rt.copy(); rec['tt']=pb.tt.copy()
    else:
        r=pb.resid(); rec['res_rms']=np.sqrt(np.mean(r**2)); rec['frac_gt_huber']=np.mean(np.linalg.norm(r,axis=1)>1)
    if fi:
        formal_sd(pb,rec,mode,with_sig=True)
    out[name]=rec
    msg=f"{name:28s} F={pb.F} N={pb.N} res_rms={rec['res_rms']:.4f}px"
    if mode=='free': msg+=f" pos={rec['pos_rms_mm']:.2f}mm xyz={np.round(rec['pos_rms_xyz_mm'],2)} rot={rec['rot_rms_deg']:.3f}deg xyz={np.round(rec['rot_rms_xyz_deg'],3)} scale={rec['scale']:.5f}"
    if fi: msg+="\n    k="+' '.join(f"{INAMES[i]}={pb.k[i]:.6g}(sd {s:.2g})" for i,s in zip(fi,rec['sd']))
    print(msg+f"  [{rec['time']:.0f}s, {pb.niter} it, {pb.term}]",flush=True)
    pickle.dump(out,open(os.path.join(OUT, f'results_step{step}.pkl'),'wb'))
    return pb
obsb=bias_correct(obs0)
I8=list(range(8)); I9=list(range(9))
# Q1
do('Q1_fixed_raw',obs0,'free',[])
do('Q1_fixed_bias',obsb,'free',[])
# Q4
for dx in (+0.5,-0.5):
    do(f'Q4_fixed_raw_shift{dx:+.1f}',shift(obs0,dx),'free',[])
    do(f'Q4_fixed_bias_shift{dx:+.1f}',shift(obsb,dx),'free',[])
# Q2
do('Q2_free8_raw',obs0,'free',I8); do('Q2_free8_bias',obsb,'free',I8)
do('Q2_free9_raw',obs0,'free',I9); do('Q2_free9_bias',obsb,'free',I9)
# Q3
do('Q3_board8_raw',obs0,'board',I8); do('Q3_board8_bias',obsb,'board',I8)
do('Q3_board9_raw',obs0,'board',I9); do('Q3_board9_bias',obsb,'board',I9)
do('Q3_board_fixedK_raw',obs0,'board',[]); do('Q3_board_fixedK_bias',obsb,'board',[])
# cross: free map with board-implied intrinsics fixed
do('X_fixedKboard8_raw',obs0,'free',[],kinit=out['Q3_board8_raw']['k']); do('X_fixedKboard8_bias',obsb,'free',[],kinit=out['Q3_board8_bias']['k'])
