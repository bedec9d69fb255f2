"""python3 tables.py : robust residual measures + L6 per-tag grid from stored results (results_step2.pkl, results_ext_step2.pkl, results_slow200.pkl)"""
import pickle; from ba import *
R=pickle.load(open('results_step2.pkl','rb')); L=pickle.load(open('results_slow200.pkl','rb')); E=pickle.load(open('results_ext_step2.pkl','rb'))
for src,names in [(R,['Q1_fixed_raw','Q1_fixed_bias','Q4_fixed_raw_shift+0.5','Q4_fixed_raw_shift-0.5','Q4_fixed_bias_shift+0.5','Q4_fixed_bias_shift-0.5','Q2_free8_raw','Q2_free8_bias','Q2_free9_raw','Q2_free9_bias','X_fixedKboard8_bias']),
                  (E,['E6_K9_ay_bias']),(L,['L1_fixedK_bias022','L1p_fixedK_bias022_shift+0.5','L1m_fixedK_bias022_shift-0.5','L3_K8_bias022','L5_K9_bias022','L6_K9_bias022_ay'])]:
    for n in names:
        r=src[n]; print(f"{n:30s} res_rms={r['res_rms']:.4f} res_rms(|e|<3px)={r['res_rms_inl']:.4f} median|e|={r['med_err']:.3f} frac|e|>1px={100*r['frac_gt_huber']:.2f}% pos={r['pos_rms_mm']:.2f} rot={r['rot_rms_deg']:.3f} rotxyz={np.round(r['rot_rms_xyz_deg'],3)} mean_rot_err={np.round(r['rv'].mean(0),3)}")
r=L['L6_K9_bias022_ay']; print('\nL6 (slow<200, K9 + tag aspect ay, bias-corr) per-tag rotation error about board X'); print(grid6(r['rv'][:,0])); print('about board Y'); print(grid6(r['rv'][:,1]))
print('per-tag |rot err| max: L5 %.2f L6 %.2f Q1 %.2f Q2 %.2f'%tuple(np.linalg.norm(x['rv'],axis=1).max() for x in [L['L5_K9_bias022'],L['L6_K9_bias022_ay'],R['Q1_fixed_bias'],R['Q2_free9_bias']]))
