"""Bundle adjustment study: own Levenberg-Marquardt (Schur complement on camera poses, Huber IRLS),
analytic-free (central finite-difference, vectorised) Jacobians.  Single-thread."""
import os
os.environ.setdefault('OMP_NUM_THREADS','1'); os.environ.setdefault('OPENBLAS_NUM_THREADS','1')
import numpy as np, scipy.sparse as sp, time
from load import load, OUT

S=0.088; PITCH=0.088*1.3
K0=np.array([458.654,457.296,367.215,248.375,-0.28340811,0.07395907,0.00019359,1.76187114e-05,0.0, 0,0,0, 1.0,1.0, 0.0,0.0, 0,0,0,0, 0,0,0,0])
# 20: rolling-shutter line delay (us/row): pred += tau*1e-6*vel*(v-240) | 21: time offset (ms): pred += dt*1e-3*vel
# 22: speed-dependent inward bias (px per 1000 px/s): pred -= g*|vel|/1000*dir
# 23: motion-blur edge model: each quad edge shifted inward by e*|vel.n_edge|/1000 px (e in px per 1000 px/s normal speed)
# parameter vector (radtan model): 0-3 fx fy cx cy | 4 k1 5 k2 6 p1 7 p2 8 k3 | 9-11 k4 k5 k6 (OpenCV rational denominator)
# | 12 ax 13 ay : tag/board metric scale multipliers along tag x / y | 14 bx 15 by : inward corner bias (px) | 16-19 s1..s4 thin prism
# for model 'kb' (Kannala-Brandt/equidistant) slots 4..7 are k1..k4 of theta_d = th(1+k1 th^2+..+k4 th^8), other distortion slots unused
INAMES=['fx','fy','cx','cy','k1','k2','p1','p2','k3','k4','k5','k6','ax','ay','bx','by','s1','s2','s3','s4','rs_us_per_row','dt_ms','g_speedbias','e_edgeblur']
INAMES_KB=['fx','fy','cx','cy','k1','k2','k3','k4']
AX,AY,BX,BY=12,13,14,15
QLOC=np.array([[-S/2,-S/2,0],[S/2,-S/2,0],[S/2,S/2,0],[-S/2,S/2,0]])  # corner order BL,BR,TR,TL

def grid_centre(t):
    t=np.asarray(t); return np.stack([(t%6)*PITCH+S/2,(t//6)*PITCH+S/2,0*t],-1).astype(float)

def expso3(w):
    w=np.atleast_2d(w); th=np.linalg.norm(w,axis=1)[:,None,None]
    K=np.zeros((len(w),3,3)); K[:,0,1]=-w[:,2];K[:,0,2]=w[:,1];K[:,1,0]=w[:,2];K[:,1,2]=-w[:,0];K[:,2,0]=-w[:,1];K[:,2,1]=w[:,0]
    th2=np.maximum(th,1e-12)
    A=np.where(th<1e-8,1.0,np.sin(th2)/th2); B=np.where(th<1e-8,0.5,(1-np.cos(th2))/th2**2)
    return np.eye(3)[None]+A*K+B*(K@K)
def logso3(R):
    R=np.atleast_3d(R) if R.ndim==3 else R[None]
    c=np.clip((np.trace(R,axis1=1,axis2=2)-1)/2,-1,1); th=np.arccos(c)
    v=np.stack([R[:,2,1]-R[:,1,2],R[:,0,2]-R[:,2,0],R[:,1,0]-R[:,0,1]],-1)
    s=np.where(th<1e-8,1.0,th/np.maximum(2*np.sin(th),1e-12)); s=np.where(th<1e-8,0.5,s)
    return v*s[:,None]

def distort(x,y,k):
    fx,fy,cx,cy,k1,k2,p1,p2,k3=k[:9]
    r2=x*x+y*y; rad=1+k1*r2+k2*r2*r2+k3*r2**3
    if len(k)>9:
        rad=rad/(1+k[9]*r2+k[10]*r2*r2+k[11]*r2**3)
    xd=x*rad+2*p1*x*y+p2*(r2+2*x*x); yd=y*rad+p1*(r2+2*y*y)+2*p2*x*y
    if len(k)>16:
        xd=xd+k[16]*r2+k[17]*r2*r2; yd=yd+k[18]*r2+k[19]*r2*r2
    return np.stack([fx*xd+cx,fy*yd+cy],-1)
def distort_kb(X,k):
    fx,fy,cx,cy,k1,k2,k3,k4=k[:8]
    r=np.hypot(X[:,0],X[:,1]); th=np.arctan2(r,X[:,2]); t2=th*th
    thd=th*(1+k1*t2+k2*t2**2+k3*t2**3+k4*t2**4); sc=np.where(r>1e-12,thd/np.maximum(r,1e-12),1/X[:,2])
    return np.stack([fx*X[:,0]*sc+cx,fy*X[:,1]*sc+cy],-1)
def kb_from_radtan(k):
    r=np.linspace(1e-3,1.3,400); rd=r*(1+k[4]*r**2+k[5]*r**4+k[8]*r**6); th=np.arctan(r)
    A=np.stack([th**3,th**5,th**7,th**9],1); c=np.linalg.lstsq(A,rd-th,rcond=None)[0]
    kk=k.copy(); kk[4:8]=c; kk[8:12]=0; return kk
def undistort(uv,k,it=30):
    fx,fy,cx,cy=k[:4]; xd=(uv[:,0]-cx)/fx; yd=(uv[:,1]-cy)/fy; x,y=xd.copy(),yd.copy()
    for _ in range(it):
        p=distort(x,y,np.r_[1,1,0,0,k[4:9]]); x=x-(p[:,0]-xd); y=y-(p[:,1]-yd)
    return np.stack([x,y],-1)

def homography_pose(P2,xn):
    A=[]
    for (X,Y),(u,v) in zip(P2,xn):
        A.append([X,Y,1,0,0,0,-u*X,-u*Y,-u]); A.append([0,0,0,X,Y,1,-v*X,-v*Y,-v])
    H=np.linalg.svd(np.array(A))[2][-1].reshape(3,3)
    l=1/np.linalg.norm(H[:,0]); H=H*l*np.sign(H[2,2]) # z>0
    r1,r2,t=H[:,0],H[:,1],H[:,2]; R=np.stack([r1,r2,np.cross(r1,r2)],1)
    U,_,Vt=np.linalg.svd(R); R=U@Vt
    if np.linalg.det(R)<0: R=U@np.diag([1,1,-1])@Vt
    return R,t

class Problem:
    """mode 'free': world pts = R_t q + t_t (tag poses free, tag0 fixed = gauge)
       mode 'board': world pts = known board positions, no tag params."""
    def __init__(s,obs,frames,mode,free_intr,kinit=K0,huber=1.0,verbose=True,biasmodel='radial',cam='radtan'):
        s.cam=cam
        s.mode=mode; s.free_intr=list(free_intr); s.huber=huber; s.verbose=verbose
        m=np.isin(obs['frame'],frames)
        s.kp=obs['kp'][m].copy(); s.P=obs['p'][m]; s.tag=obs['tag'][m]; s.ci=obs['ci'][m]
        uf,s.fi=np.unique(obs['frame'][m],return_inverse=True); s.frames=uf; s.F=len(uf); s.N=len(s.kp)
        s.q=QLOC[s.ci]; s.k=np.r_[np.array(kinit,float),K0[len(kinit):]]
        key=s.fi*100+s.tag; u,inv=np.unique(key,return_inverse=True); c=np.zeros((len(u),2)); np.add.at(c,inv,s.kp); c/=np.bincount(inv)[:,None]
        d=s.kp-c[inv]; s.dir=d/np.linalg.norm(d,axis=1)[:,None]
        if biasmodel=='edge': s.dir=edge_dirs(s.kp,s.fi*100+s.tag,s.ci)
        vel=obs['vel'][m] if 'vel' in obs else np.zeros_like(s.kp); vel=np.nan_to_num(vel)
        sp_=np.linalg.norm(vel,axis=1)[:,None]
        s.fields=[1e-6*vel*(s.kp[:,1:2]-240.0), 1e-3*vel, -sp_/1000*s.dir, -edge_blur_field(s.kp,vel,s.fi*100+s.tag,s.ci)]
        s.Rt=np.repeat(np.eye(3)[None],36,0); s.tt=grid_centre(np.arange(36))
        # init camera poses via homography on undistorted points (given intrinsics)
        s.Rc=np.zeros((s.F,3,3)); s.tc=np.zeros((s.F,3))
        xn=undistort(s.kp,K0)
        for f in range(s.F):
            i=np.where(s.fi==f)[0]; R,t=homography_pose(s.P[i,:2],xn[i]); s.Rc[f]=R; s.tc[f]=t
        s.wt=np.ones(s.N)
    def world(s,Rt=None,tt=None,k=None):
        k=s.k if k is None else k; a=np.array([k[AX],k[AY],1.0])
        if s.mode=='board': return s.P*a
        Rt=s.Rt if Rt is None else Rt; tt=s.tt if tt is None else tt
        return np.einsum('nij,nj->ni',Rt[s.tag],s.q*a)+tt[s.tag]
    def project(s,Rc=None,tc=None,Rt=None,tt=None,k=None):
        Rc=s.Rc if Rc is None else Rc; tc=s.tc if tc is None else tc; k=s.k if k is None else k
        pw=s.world(Rt,tt,k); pc=np.einsum('nij,nj->ni',Rc[s.fi],pw)+tc[s.fi]
        uv=distort_kb(pc,k) if s.cam=='kb' else distort(pc[:,0]/pc[:,2],pc[:,1]/pc[:,2],k)
        return uv-k[BX:BY+1]*s.dir+sum(k[20+j]*s.fields[j] for j in range(4))
    def resid(s,**kw): return (s.project(**kw)-s.kp)
    def ntagpar(s): return 0 if s.mode=='board' else 6*35
    def jac(s):
        """returns Jp (N,2,6) wrt own camera pose, Jt (N,2,6) wrt own tag pose, Jk (N,2,nk)"""
        e=1e-6; Jp=np.zeros((s.N,2,6)); Jt=np.zeros((s.N,2,6)); Jk=np.zeros((s.N,2,len(s.free_intr)))
        for d in range(6):
            for sg in (1,-1):
                if d<3:
                    w=np.zeros(3); w[d]=sg*e; Rc=expso3(w)[0][None]@s.Rc; tc=(expso3(w)[0]@s.tc.T).T  # left-mult whole pose
                    r=s.project(Rc=Rc,tc=tc)
                else:
                    tc=s.tc.copy(); tc[:,d-3]+=sg*e; r=s.project(tc=tc)
                Jp[:,:,d]+=sg*r/(2*e)
        if s.mode=='free':
            for d in range(6):
                for sg in (1,-1):
                    if d<3:
                        w=np.zeros(3); w[d]=sg*e; Rt=expso3(w)[0][None]@s.Rt; tt=(expso3(w)[0]@s.tt.T).T
                        r=s.project(Rt=Rt,tt=tt)
                    else:
                        tt=s.tt.copy(); tt[:,d-3]+=sg*e; r=s.project(tt=tt)
                    Jt[:,:,d]+=sg*r/(2*e)
        for j,ii in enumerate(s.free_intr):
            h=1e-4 if (ii<4 or ii in (BX,BY) or ii>=20) else 1e-7
            for sg in (1,-1):
                k=s.k.copy(); k[ii]+=sg*h; Jk[:,:,j]+=sg*s.project(k=k)/(2*h)
        return Jp,Jt,Jk
    def apply(s,dp,dl):
        dp=dp.reshape(s.F,6); E=expso3(dp[:,:3]); s.Rc=E@s.Rc; s.tc=np.einsum('fij,fj->fi',E,s.tc)+dp[:,3:]
        if s.mode=='free':
            dt=np.zeros((36,6)); dt[1:]=dl[:210].reshape(35,6); E=expso3(dt[:,:3]); s.Rt=E@s.Rt; s.tt=np.einsum('fij,fj->fi',E,s.tt)+dt[:,3:]
        nt=s.ntagpar()
        for j,ii in enumerate(s.free_intr): s.k[ii]+=dl[nt+j]
    def state(s): return [a.copy() for a in (s.Rc,s.tc,s.Rt,s.tt,s.k)]
    def setstate(s,st): s.Rc,s.tc,s.Rt,s.tt,s.k=[a.copy() for a in st]
    hmode='corner'   # 'corner': Huber on the 2-D corner error norm; 'component': Huber per x/y residual (as scipy's loss='huber')
    def cost(s,r=None):
        r=s.resid() if r is None else r; d=s.huber
        e=np.abs(r) if s.hmode=='component' else np.linalg.norm(r,axis=1)
        return np.sum(np.where(e<=d,e*e,2*d*e-d*d))
    def weights(s,r):
        if s.hmode=='component':
            e=np.abs(r); return np.where(e<=s.huber,1.0,s.huber/np.maximum(e,1e-12))
        e=np.linalg.norm(r,axis=1); return np.where(e<=s.huber,1.0,s.huber/np.maximum(e,1e-12))
    def normal(s):
        r=s.resid(); w=s.weights(r); Jp,Jt,Jk=s.jac()
        w2=np.broadcast_to(w[:,None],r.shape) if w.ndim==1 else w
        sw=np.sqrt(w2)[:,:,None]; Jp=Jp*sw; Jt=Jt*sw; Jk=Jk*sw; rw=r*sw[:,:,0]
        nt=s.ntagpar(); L=nt+Jk.shape[2]
        # Jl: (N*2, L) sparse
        rows=np.repeat(np.arange(2*s.N),6)
        cols_l=[];vals_l=[];rows_l=[]
        if nt:
            tm=s.tag>0; idx=np.where(tm)[0]
            rr=(2*idx[:,None]+np.arange(2)[None,:]) # (n,2)
            cc=6*(s.tag[idx]-1)[:,None]+np.arange(6)[None]
            rows_l.append(np.repeat(rr.reshape(-1),6)); cols_l.append(np.repeat(cc[:,None,:],2,1).reshape(-1)); vals_l.append(Jt[idx].reshape(-1))
        nk=Jk.shape[2]
        if nk:
            rows_l.append(np.repeat(np.arange(2*s.N),nk)); cols_l.append(np.tile(nt+np.arange(nk),2*s.N)); vals_l.append(Jk.reshape(-1))
        Jl=sp.csr_matrix((np.concatenate(vals_l),(np.concatenate(rows_l),np.concatenate(cols_l))),shape=(2*s.N,L)) if L else None
        Jpm=sp.csr_matrix((Jp.reshape(-1),(rows,(np.repeat(6*s.fi,2)[:,None]+np.arange(6)[None]).reshape(-1))),shape=(2*s.N,6*s.F))
        rv=rw.reshape(-1)
        # blocks
        Hpp=np.zeros((s.F,6,6)); np.add.at(Hpp,s.fi,np.einsum('nai,naj->nij',Jp,Jp))
        gp=np.zeros((s.F,6)); np.add.at(gp,s.fi,np.einsum('nai,na->ni',Jp,rw))
        if L:
            Hpl=(Jpm.T@Jl).toarray(); Hll=(Jl.T@Jl).toarray(); gl=Jl.T@rv
        else: Hpl=Hll=gl=None
        return dict(Hpp=Hpp,gp=gp.reshape(-1),Hpl=Hpl,Hll=Hll,gl=gl,r=r,w=w,L=L)
    def solve(s,NE,lam):
        Hpp=NE['Hpp'].copy(); d=np.einsum('fii->fi',Hpp); Hpp[:,np.arange(6),np.arange(6)]+=lam*d+1e-12
        Hi=np.linalg.inv(Hpp); gp=NE['gp'].reshape(s.F,6)
        if NE['L']==0:
            dp=-np.einsum('fij,fj->fi',Hi,gp); return dp.reshape(-1),np.zeros(0)
        L=NE['L']; Hpl=NE['Hpl'].reshape(s.F,6,L)
        HiHpl=np.einsum('fij,fjl->fil',Hi,Hpl)
        Hll=NE['Hll'].copy(); Hll[np.arange(L),np.arange(L)]*=(1+lam)
        Sc=Hll-np.einsum('fil,fim->lm',Hpl,HiHpl)
        rhs=-NE['gl']+np.einsum('fil,fi->l',HiHpl,gp)
        dl=np.linalg.solve(Sc,rhs)
        dp=-np.einsum('fij,fj->fi',Hi,gp+np.einsum('fil,l->fi',Hpl,dl))
        return dp.reshape(-1),dl
    def run(s,maxit=60,tol=1e-10):
        lam=1e-4; c=s.cost(); t0=time.time()
        for it in range(maxit):
            NE=s.normal(); st=s.state()
            while True:
                dp,dl=s.solve(NE,lam); s.apply(dp,dl); cn=s.cost()
                if cn<c: lam=max(lam/5,1e-9); break
                s.setstate(st); lam*=10
                if lam>1e8: break
            if s.verbose: print(f'  it {it} cost {cn:.6f} lam {lam:.1e} |dl| {np.abs(dl).max() if len(dl) else 0:.2e} t {time.time()-t0:.0f}s',flush=True)
            if lam>1e8 or (c-cn)/c<tol:
                s.term='converged (rel. cost decrease %.1e)'%((c-cn)/c) if lam<=1e8 else 'stopped: no decrease (lam>1e8)'; break
            c=cn
        else: s.term='MAXIT reached'
        s.niter=it+1
        s.NE=s.normal(); return s
    def covariance(s):
        """cov of the (tag,intrinsics) block = sigma^2 * Schur^-1 ; sigma^2 from weighted residuals"""
        NE=s.NE; L=NE['L']; Hi=np.linalg.inv(NE['Hpp']); Hpl=NE['Hpl'].reshape(s.F,6,L)
        Sc=NE['Hll']-np.einsum('fil,fim->lm',Hpl,np.einsum('fij,fjl->fil',Hi,Hpl))
        r=NE['r']; w=NE['w']; w2=w[:,None] if w.ndim==1 else w; dof=2*s.N-6*s.F-L; sig2=np.sum(w2*r*r)/dof
        return sig2*np.linalg.inv(Sc),sig2

def kabsch(A,B):
    """find R,t minimising |R A + t - B|"""
    ca,cb=A.mean(0),B.mean(0); H=(A-ca).T@(B-cb); U,_,Vt=np.linalg.svd(H)
    D=np.diag([1,1,np.sign(np.linalg.det(Vt.T@U.T))]); R=Vt.T@D@U.T; return R,cb-R@ca

def evaluate(pb):
    """SE3-align estimated tag centres to the grid; per-tag rotation error vectors (deg, board frame)"""
    G=grid_centre(np.arange(36)); R,t=kabsch(pb.tt,G)
    dpos=(pb.tt@R.T+t)-G; Rerr=np.einsum('ij,njk->nik',R,pb.Rt)  # R_grid=I
    rv=np.degrees(logso3(Rerr))
    r=pb.resid(); e=np.linalg.norm(r,axis=1)
    return dict(pos_rms_mm=1e3*np.sqrt(np.mean(np.sum(dpos**2,1))), pos_rms_xyz_mm=1e3*np.sqrt(np.mean(dpos**2,0)),
                rot_rms_deg=np.sqrt(np.mean(np.sum(rv**2,1))), rot_rms_xyz_deg=np.sqrt(np.mean(rv**2,0)), rv=rv, dpos=dpos,
                res_rms=np.sqrt(np.mean(r**2)), res_rms_inl=np.sqrt(np.mean(r[e<3]**2)), frac_gt_huber=np.mean(e>pb.huber), frac_gt3=np.mean(e>3),
                med_err=np.median(e))

def edge_dirs(kp,key,ci):
    """corner displacement per 1 px outward shift of each of the quad's 4 edge lines"""
    o=np.lexsort((ci,key)); K=kp[o].reshape(-1,4,2); out=np.zeros_like(K)
    c=K.mean(1,keepdims=True)
    for j in range(4):
        P=K[:,j]; A=K[:,(j-1)%4]; B=K[:,(j+1)%4]
        def nrm(e):
            n=np.stack([e[:,1],-e[:,0]],-1); n/=np.linalg.norm(n,axis=1)[:,None]; 
            sg=np.sign(np.sum(n*(P-c[:,0]),1)); return n*sg[:,None]   # outward
        n1=nrm(P-A); n2=nrm(B-P); M=np.stack([n1,n2],1)  # v.n1=1, v.n2=1
        out[:,j]=np.linalg.solve(M,np.ones((len(P),2)))
    res=np.zeros_like(kp); res[o]=out.reshape(-1,2); return res
def edge_blur_field(kp,vel,key,ci):
    """outward corner displacement when each quad edge moves outward by |v_tag . n_edge|/1000 px"""
    o=np.lexsort((ci,key)); K=kp[o].reshape(-1,4,2); V=vel[o].reshape(-1,4,2).mean(1); out=np.zeros_like(K)
    c=K.mean(1,keepdims=True)
    for j in range(4):
        P=K[:,j]; A=K[:,(j-1)%4]; B=K[:,(j+1)%4]
        def nrm(e):
            n=np.stack([e[:,1],-e[:,0]],-1); n/=np.linalg.norm(n,axis=1)[:,None]
            sg=np.sign(np.sum(n*(P-c[:,0]),1)); return n*sg[:,None]
        n1=nrm(P-A); n2=nrm(B-P); M=np.stack([n1,n2],1)
        d=np.stack([np.abs(np.sum(V*n1,1)),np.abs(np.sum(V*n2,1))],1)/1000
        out[:,j]=np.linalg.solve(M,d)
    res=np.zeros_like(kp); res[o]=out.reshape(-1,2); return res
def formal_sd(pb, rec, mode, with_sig=False):
    """Formal (Gauss-Newton) standard deviations of the free camera parameters into rec ('sd', 'corr', optionally
    'sig'), and for mode 'free' the mean formal sd of the tag rotations [deg] and positions [mm]; returns sd."""
    C,sig2=pb.covariance(); nt=pb.ntagpar(); Ck=C[nt:,nt:]; sd=np.sqrt(np.diag(Ck)); rec['sd']=sd; rec['corr']=Ck/np.outer(sd,sd)
    if with_sig: rec['sig']=np.sqrt(sig2)
    if mode=='free':
        sdt=np.sqrt(np.diag(C[:nt,:nt])).reshape(35,6); rec['sd_tag_rot_deg']=np.degrees(sdt[:,:3]).mean(0); rec['sd_tag_pos_mm']=1e3*sdt[:,3:].mean(0)
    return sd

def bias_correct(obs,b=0.22):
    kp=obs['kp'].copy(); key=obs['frame']*100+obs['tag']
    u,inv=np.unique(key,return_inverse=True); c=np.zeros((len(u),2)); np.add.at(c,inv,kp); c/=4
    d=kp-c[inv]; kp+=b*d/np.linalg.norm(d,axis=1)[:,None]; o=dict(obs); o['kp']=kp; return o
def shift(obs,dx):
    o=dict(obs); o['kp']=obs['kp']+dx; return o

def grid6(v,fmt='{:+6.2f}'):
    """print 6x6 with top row = ids 30..35 (board y up)"""
    lines=[]
    for row in range(5,-1,-1): lines.append(' '.join(fmt.format(v[row*6+c]) for c in range(6)))
    return '\n'.join(lines)
