import sys, re, subprocess, bisect, collections
out, binary = sys.argv[1], sys.argv[2]
cost = collections.Counter()
addr = 0; skip = False
for line in open(out):
    if line.startswith('calls='):
        skip = True; continue
    t = line.split()
    if not t or not re.match(r'^(0x[0-9a-f]+|\+\d+|-\d+|\*)$', t[0]) or len(t) < 2:
        continue
    a = t[0]
    if a.startswith('0x'): addr = int(a, 16)
    elif a[0] in '+-': addr += int(a)
    if skip:
        skip = False; continue
    cost[addr] += int(t[-1])
syms = []
for l in subprocess.run(['nm', '-S', '--defined-only', binary], capture_output=True, text=True).stdout.splitlines():
    p = l.split()
    if len(p) == 4 and p[2] in 'tTwW':
        syms.append((int(p[0], 16), int(p[1], 16), p[3]))
syms.sort()
starts = [s[0] for s in syms]
per = collections.Counter()
for a, c in cost.items():
    k = bisect.bisect_right(starts, a) - 1
    name = syms[k][2] if k >= 0 and a < syms[k][0] + syms[k][1] else '?'
    per[(name, hex(syms[k][0]) if k>=0 else '')] += c
tot = sum(cost.values())
dem = subprocess.run(['rustfilt'], input='\n'.join(n for (n, _) in per), capture_output=True, text=True).stdout.splitlines() if False else None
for (n, s), c in per.most_common(int(sys.argv[3]) if len(sys.argv) > 3 else 25):
    print(f"{c:14,d} {100*c/tot:5.1f}% {s} {n[:150]}")
print(tot)
