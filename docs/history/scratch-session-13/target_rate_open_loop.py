import sys,glob,numpy as np
from scenarios.roll_tracking import error_response
from scenarios.metrics import roll_tracking_rows
kp,kd=35.0,12.0
for d in sys.argv[1:]:
    out=[]
    for f in sorted(glob.glob(d+'/*/trajectory.npz')):
        z=np.load(f); t=z['t']; dt=0.02
        up=(z['two_wheel']>0)&(z['phase_balance']>0); sel=roll_tracking_rows(t,up); i0=int(np.argmax(sel))
        r=z['roll_target']; rd=np.gradient(r,dt); rdd=np.gradient(rd,dt)
        a=error_response((-kd*rd-rdd)[i0:],dt,kp,kd); b=error_response((-rdd)[i0:],dt,kp,kd); c=error_response((-kd*rd)[i0:],dt,kp,kd)
        m=sel[i0:]; R=lambda x: np.degrees(np.sqrt(np.mean(x[m]**2)))
        out.append((R(a),R(b),R(c)))
    o=np.mean(out,axis=0); print(d,'target part: as is %.2f, with rate ff (only -re_dd left) %.2f, with accel ff only %.2f'%tuple(o))
