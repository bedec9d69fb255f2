"""python3 scipy_check.py STEP KSET(fixed|K9): same free-map BA solved with scipy.optimize.least_squares
(trf, sparse jac_sparsity, x_scale='jac', loss='huber', f_scale=1) to cross-check the custom LM solver."""
import sys,time; from ba import *; from scipy.optimize import least_squares
obs=bias_correct(load()); step=int(sys.argv[1]); kset=sys.argv[2]
fr=np.unique(obs['frame']); cnt=np.bincount(obs['frame']); fr=fr[cnt[fr]>=24][::step]
fi=[] if kset=='fixed' else list(range(9))
pb=Problem(obs,fr,'free',fi,verbose=False); F=pb.F; N=pb.N; nk=len(fi)
x0=np.r_[logso3(pb.Rc).ravel(),pb.tc.ravel(),np.zeros(35*3),pb.tt[1:].ravel(),pb.k[fi]]
def unpack(x):
    Rc=expso3(x[:3*F].reshape(F,3)); tc=x[3*F:6*F].reshape(F,3); o=6*F
    Rt=np.repeat(np.eye(3)[None],36,0); Rt[1:]=expso3(x[o:o+105].reshape(35,3)); tt=pb.tt.copy(); tt[1:]=x[o+105:o+210].reshape(35,3)
    k=pb.k.copy(); k[fi]=x[o+210:]; return Rc,tc,Rt,tt,k
def fun(x):
    Rc,tc,Rt,tt,k=unpack(x); return pb.resid(Rc=Rc,tc=tc,Rt=Rt,tt=tt,k=k).ravel()
rows=np.arange(2*N); n=rows//2; f=pb.fi[n]; t=pb.tag[n]
R=[];C=[]
for d in range(3): R+= [rows,rows]; C+=[3*f+d, 3*F+3*f+d]
m=t>0
for d in range(3): R+=[rows[m],rows[m]]; C+=[6*F+3*(t[m]-1)+d, 6*F+105+3*(t[m]-1)+d]
for j in range(nk): R.append(rows); C.append(np.full(2*N,6*F+210+j))
R=np.concatenate(R); C=np.concatenate(C)
S=sp.csr_matrix((np.ones(len(R)),(R,C)),shape=(2*N,len(x0)))
t0=time.time()
sol=least_squares(fun,x0,jac_sparsity=S,method='trf',x_scale='jac',loss='huber',f_scale=1.0,max_nfev=int(sys.argv[3]) if len(sys.argv)>3 else 1000,verbose=1,xtol=1e-10,ftol=1e-10,gtol=1e-10)
print('scipy time',time.time()-t0,'status',sol.status,sol.message,'nfev',sol.nfev)
np.save(os.path.join(OUT, 'scipy_x_%s.npy')%kset,sol.x)
pb.Rc,pb.tc,pb.Rt,pb.tt,pb.k=unpack(sol.x); ev=evaluate(pb)
print(f"SCIPY  {kset} F={F} res={ev['res_rms']:.4f} pos={ev['pos_rms_mm']:.3f}mm rot={ev['rot_rms_deg']:.3f} xyz={np.round(ev['rot_rms_xyz_deg'],3)} k={np.round(pb.k[:9],5)}")
pb.hmode='component'; c_sc=pb.cost()
pb2=Problem(obs,fr,'free',fi,verbose=False); pb2.hmode='component'; pb2.run(maxit=300); ev2=evaluate(pb2)
print('component-Huber cost (sum rho, scipy cost = 0.5*this): scipy solution',c_sc,' own-LM solution',pb2.cost())
print(f"OWN-LM(component huber) {kset} F={F} res={ev2['res_rms']:.4f} pos={ev2['pos_rms_mm']:.3f}mm rot={ev2['rot_rms_deg']:.3f} xyz={np.round(ev2['rot_rms_xyz_deg'],3)} k={np.round(pb2.k[:9],5)} ({pb2.niter} it, {pb2.term})")
print('max |rot err difference| between solvers (deg):',np.abs(ev['rv']-ev2['rv']).max())
i=np.argmax(np.abs(ev['rv']-ev2['rv']).max(1)); print('worst tag',i,'scipy',ev['rv'][i],'own',ev2['rv'][i])
pb.run(maxit=300); ev3=evaluate(pb); print(f"own-LM restarted from scipy solution: res={ev3['res_rms']:.4f} rot={ev3['rot_rms_deg']:.3f} cost={pb.cost()} max|diff to own-LM| {np.abs(ev3['rv']-ev2['rv']).max():.2e} deg ({pb.niter} it)")
