"""python3 viewsplit.py STEP : after a full free-map self-cal BA (radtan k1k2p1p2k3 free, 0.22px bias corrected),
re-estimate each tag pose with cameras+intrinsics FIXED, from subsets of views binned by viewing angle."""
import sys; from ba import *; from scipy.optimize import least_squares
obs0=load(); step=int(sys.argv[1]) if len(sys.argv)>1 else 2
fr=np.unique(obs0['frame']); cnt=np.bincount(obs0['frame']); fr=fr[cnt[fr]>=24][::step]
pb=Problem(bias_correct(obs0),fr,'free',list(range(9)),verbose=False); pb.run(maxit=200); ev=evaluate(pb)
print('full BA rot rms',ev['rot_rms_deg'],'res',ev['res_rms'])
G=grid_centre(np.arange(36)); Ra,ta=kabsch(pb.tt,G)
camc=-np.einsum('fji,fj->fi',pb.Rc,pb.tc)
# per-observation viewing angles in (estimated) tag frame
v=np.einsum('nji,nj->ni',pb.Rt[pb.tag],camc[pb.fi]-pb.tt[pb.tag]); v/=np.linalg.norm(v,axis=1)[:,None]
ax_=np.degrees(np.arctan2(v[:,1],v[:,2])); ay_=np.degrees(np.arctan2(v[:,0],v[:,2]))
def fit_tag(t,m):
    idx=np.where((pb.tag==t)&m)[0]
    if len(idx)<4*8: return np.full(3,np.nan)
    def res(x):
        R=expso3(x[:3])[0]@pb.Rt[t]; tt=pb.tt[t]+x[3:]
        pw=pb.q[idx]@R.T+tt; pc=np.einsum('nij,nj->ni',pb.Rc[pb.fi[idx]],pw)+pb.tc[pb.fi[idx]]
        return (distort(pc[:,0]/pc[:,2],pc[:,1]/pc[:,2],pb.k)-pb.k[BX:BY+1]*pb.dir[idx]-pb.kp[idx]).ravel()
    x=least_squares(res,np.zeros(6),loss='huber',f_scale=1.0).x
    R=Ra@expso3(x[:3])[0]@pb.Rt[t]; return np.degrees(logso3(R)[0])
bins=[(-90,-10),(-10,10),(10,25),(25,90)]
print('rotation error ABOUT BOARD X (deg) per tag, re-estimated from views binned by viewing angle about x (atan2(vy,vz) in tag frame)')
resx={}
for b in bins:
    m=(ax_>=b[0])&(ax_<b[1]); r=np.array([fit_tag(t,m) for t in range(36)]); resx[b]=r
    print(f'bin {b} n_obs={m.sum()//4} mean over tags rot_x={np.nanmean(r[:,0]):+.3f} rms={np.sqrt(np.nanmean(r[:,0]**2)):.3f}  (rot_y mean {np.nanmean(r[:,1]):+.3f})')
    print(grid6(r[:,0]))
print('rotation error ABOUT BOARD Y per tag, views binned by viewing angle about y (atan2(vx,vz))')
for b in bins:
    m=(ay_>=b[0])&(ay_<b[1]); r=np.array([fit_tag(t,m) for t in range(36)])
    print(f'bin {b} n_obs={m.sum()//4} mean rot_y={np.nanmean(r[:,1]):+.3f} rms={np.sqrt(np.nanmean(r[:,1]**2)):.3f} (rot_x mean {np.nanmean(r[:,0]):+.3f})')
# time split
half=np.median(pb.fi)
for nm,m in [('first half frames',pb.fi<half),('second half',pb.fi>=half)]:
    r=np.array([fit_tag(t,m) for t in range(36)]); print(nm,'rot rms',np.sqrt(np.nanmean(np.sum(r**2,1))),'rms x,y',np.sqrt(np.nanmean(r[:,:2]**2,0)))
# consistency of tilts with a bent surface through the estimated tag centres
dp=ev['dpos']; rv=np.radians(ev['rv'])
X=G[:,0]-G[:,0].mean(); Y=G[:,1]-G[:,1].mean()
# z = c0 + c1 x + c2 y + c3 x^2 + c4 xy + c5 y^2 ; slope dz/dy=theta_x, dz/dx=-theta_y
A=np.stack([np.ones(36),X,Y,X*X,X*Y,Y*Y],1); cz=np.linalg.lstsq(A,dp[:,2],rcond=None)[0]
Ax=np.stack([0*X,0*X,np.ones(36),0*X,X,2*Y],1); Ay=np.stack([0*X,np.ones(36),0*X,2*X,Y,0*X],1)
ct=np.linalg.lstsq(np.vstack([Ax,Ay]),np.r_[rv[:,0],-rv[:,1]],rcond=None)[0]
print('quadratic surface from tag-centre z:  curvature terms (x2,xy,y2) [1/m] =',np.round(cz[3:],4),' sag over 0.66m (mm) x:',1e3*cz[3]*0.33**2,' y:',1e3*cz[5]*0.33**2)
print('quadratic surface from tag tilts:     curvature terms (x2,xy,y2) [1/m] =',np.round(ct[3:],4),' sag over 0.66m (mm) x:',1e3*ct[3]*0.33**2,' y:',1e3*ct[5]*0.33**2, ' mean slopes (deg) dz/dx,dz/dy',np.degrees(ct[1:3]))
