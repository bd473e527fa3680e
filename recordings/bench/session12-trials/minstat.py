import re,collections,sys
f,A,B=sys.argv[1:4]
d=collections.defaultdict(lambda: collections.defaultdict(list))
for l in open(f):
    p=l.split(' ',2); b=p[1]
    for k,v in re.findall(r'([a-z +]+)=([0-9.]+)',p[2]):
        d[k.strip()][b].append(float(v))
for k in d:
    a,b=d[k][A],d[k][B]
    if min(a)>0.01: print(f"{k:25s} {A} min {min(a):.3f} med {sorted(a)[len(a)//2]:.3f} | {B} min {min(b):.3f} med {sorted(b)[len(b)//2]:.3f} | min ratio {min(b)/min(a):.3f}; B faster in {sum(y<x for x,y in zip(a,b))}/{len(a)} rounds")
