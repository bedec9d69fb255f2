"""python3 run_ext.py STEP : extended models (free corner bias bx,by [px], tag aspect ay, k3)"""
import sys,time,pickle; from ba import *
obs0=load(); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[cnt[fr]>=24][::step]
G=grid_centre(np.arange(36))
def scale_fit(pb):
    A=pb.tt-pb.tt.mean(0); B=G-G.mean(0); R,_=kabsch(pb.tt,G); return np.sum((A@R.T)*B)/np.sum(A*A)
out={}
def do(name,obs,mode,fi,kinit=K0):
    t=time.time(); pb=Problem(obs,fr,mode,fi,kinit=kinit,verbose=False); pb.run(maxit=150)
    rec=dict(k=pb.k.copy(),free=fi,mode=mode,F=pb.F,N=pb.N,time=time.time()-t)
    r=pb.resid(); rec['res_rms']=np.sqrt(np.mean(r**2)); rec['cost']=pb.cost()
    if mode=='free':
        ev=evaluate(pb); rec.update(ev); rec['scale']=scale_fit(pb); rec['Rt']=pb.Rt.copy(); rec['tt']=pb.tt.copy()
    sd=formal_sd(pb,rec,mode)
    out[name]=rec
    msg=f"{name:28s} res_rms={rec['res_rms']:.4f}px cost={rec['cost']:.1f}"
    if mode=='free': msg+=f" pos={rec['pos_rms_mm']:.2f}mm xyz={np.round(rec['pos_rms_xyz_mm'],2)} rot={rec['rot_rms_deg']:.3f}deg xyz={np.round(rec['rot_rms_xyz_deg'],3)} scale={rec['scale']:.5f}"
    msg+="\n    "+' '.join(f"{INAMES[i]}={pb.k[i]:.6g}(sd {s:.2g})" for i,s in zip(fi,sd))
    print(msg+f"  [{rec['time']:.0f}s, {pb.niter} it, {pb.term}]",flush=True)
    pickle.dump(out,open(os.path.join(OUT, f'results_ext_step{step}.pkl'),'wb'))
    return pb
B=[BX,BY]; AY=[AY]; I8=list(range(8)); I9=list(range(9))
do('E1_fixedK_bias',obs0,'free',B)
do('E2_fixedK_ay',bias_correct(obs0),'free',AY)
do('E3_fixedK_ay_bias',obs0,'free',AY+B)
do('E4_K8_bias',obs0,'free',I8+B)
do('E5_K9_bias',obs0,'free',I9+B)
do('E6_K9_ay_bias',obs0,'free',I9+AY+B)
do('E7_board_K9_bias',obs0,'board',I9+B)
do('E8_board_K9_ay_bias',obs0,'board',I9+AY+B)
