#!/usr/bin/env python3
"""Compare two biaxial load curves (curve.csv of any two hosts, the same columns): the peaks, q and
the volumetric strain at 0.5 % ... 5 % axial strain (linear interpolation between rows), and the
first common axial strain where |q_A - q_B| exceeds 1 % of the larger peak.

usage: compare_curves.py A/curve.csv B/curve.csv      (standard library only)
"""
import csv,sys,json
def load(p):
    rows=list(csv.DictReader(open(p)))
    return [(float(r['axial_strain']),float(r['deviatoric_stress_Pa']),float(r['volumetric_strain']),int(r['iterations']),float(r['dem_steps'])) for r in rows]
a=load(sys.argv[1]); b=load(sys.argv[2])
def at(c,e):
    for x in c:
        if abs(x[0]-e)<1e-9: return x
    # interpolate
    for x,y in zip(c,c[1:]):
        if x[0]<=e<=y[0]:
            t=(e-x[0])/(y[0]-x[0]); return (e,x[1]+t*(y[1]-x[1]),x[2]+t*(y[2]-x[2]),0,0)
    return None
def peak(c):
    m=max(c,key=lambda x:x[1]); return m
pa,pb=peak(a),peak(b)
print('peak A %.1f kPa at %.2f%%  B %.1f kPa at %.2f%%'%(pa[1]/1e3,pa[0]*100,pb[1]/1e3,pb[0]*100))
for e in [0.005,0.01,0.015,0.02,0.025,0.03,0.035,0.04,0.045,0.05]:
    x,y=at(a,e),at(b,e)
    if x and y: print('q at %.1f%%: A %.1f B %.1f kPa (%+.2f%%)  ev A %.4f B %.4f'%(e*100,x[1]/1e3,y[1]/1e3,(x[1]-y[1])/y[1]*100,x[2],y[2]))
# common increments: relative diff
pq=max(pa[1],pb[1])
bs={round(x[0],9):x for x in b}
first=None
for x in a:
    y=bs.get(round(x[0],9))
    if y and x[0]>0:
        d=abs(x[1]-y[1])/pq
        if first is None and d>0.01: first=x[0]
print('first common strain where |dq| > 1% of peak:',first)
print('A: %d rows, iterations %d, dem %.4g'%(len(a)-1,sum(x[3] for x in a),sum(x[4] for x in a)))
print('B: %d rows, iterations %d, dem %.4g'%(len(b)-1,sum(x[3] for x in b),sum(x[4] for x in b)))
# up to 1 % and beyond: the largest and the median |q_A - q_B| over the larger peak
common = [(x[0], abs(x[1] - bs[round(x[0], 9)][1]) / pq) for x in a if round(x[0], 9) in bs and x[0] > 0]
upto = [d for e, d in common if e <= 0.0105]
after = sorted(d for e, d in common if e > 0.0105)
if upto:
    print('to 1%%: largest |dq| %.2f%% of the peak' % (100 * max(upto)))
if after:
    print('after 1%%: median |dq| %.2f%%, largest %.2f%% of the peak (%d common rows)'
          % (100 * after[len(after) // 2], 100 * after[-1], len(after)))
