"""Scales the quick preset's plan by the measured/estimated job times of a smaller run
and simulates it on N cores (longest chain first, as the executors schedule).

usage: python3 predict.py SMALL/plan.json SMALL-summary.json QUICK/plan.json
(`mcqr-cli plan --preset quick --out QUICK` writes the last; the summary is
`python -m mcqr_env.ray reproduce --summary`'s.)
"""
import json, sys, collections
def load(p): return json.load(open(p))
small_plan = load(sys.argv[1])
summ = load(sys.argv[2])
quick = load(sys.argv[3])
kind = lambda j: j['kind']
est = collections.defaultdict(float); meas = collections.defaultdict(float); n = collections.Counter()
for j in small_plan['jobs']:
    t = summ['times'][j['id']]
    est[kind(j)] += j['cost_s']; meas[kind(j)] += t['job_s']; n[kind(j)] += 1
print('quick-small per kind: jobs, estimated s, measured s (job time), ratio')
ratio = {}
for k in est:
    ratio[k] = meas[k] / est[k] if est[k] else 1
    print(f'  {k:17s} {n[k]:3d} {est[k]:8.1f} {meas[k]:8.1f} {ratio[k]:5.2f}')
W_est = sum(j['cost_s'] for j in small_plan['jobs']); W = sum(t['job_s'] for t in summ['times'].values())
print(f'quick-small: Σ estimated {W_est:.1f} s, Σ measured {W:.1f} s; wall {summ["wall_s"]:.1f} s, ray init {summ["ray_init_s"]:.1f} s; task-job per job {(summ["task_s_sum"]-summ["job_s_sum"])/summ["jobs"]:.3f} s')
# quick prediction: scale each job by its kind's ratio
idx = {j['id']: i for i, j in enumerate(quick['jobs'])}
c = [j['cost_s'] * ratio.get(kind(j), 1) for j in quick['jobs']]
lvl = c[:]
for i in range(len(c)-1, -1, -1):
    for d in quick['jobs'][i]['deps']:
        k = idx[d]; lvl[k] = max(lvl[k], c[k] + lvl[i])
Wq = sum(c); CP = max(lvl)
print(f'quick: {len(c)} jobs, Σ (scaled) {Wq:.0f} s, critical path {CP:.0f} s (estimates unscaled: Σ {sum(j["cost_s"] for j in quick["jobs"]):.0f} s)')
# greedy list scheduling simulation, longest chain first, N cores
import heapq
def sim(N, over=0.0):
    missing=[len(j['deps']) for j in quick['jobs']]; dep=[[] for _ in c]
    for i,j in enumerate(quick['jobs']):
        for d in j['deps']: dep[idx[d]].append(i)
    ready=[(-lvl[i],i) for i in range(len(c)) if missing[i]==0]; heapq.heapify(ready)
    free=[0.0]*N; running=[]; t=0.0; done=0
    ev=[]  # (finish, i)
    cores=N
    while done < len(c):
        while ready and cores>0:
            _,i=heapq.heappop(ready); cores-=1; heapq.heappush(ev,(t+c[i]+over,i))
        t,i=heapq.heappop(ev); cores+=1; done+=1
        for m in dep[i]:
            missing[m]-=1
            if missing[m]==0: heapq.heappush(ready,(-lvl[m],m))
    return t
for N in [1,2,4,8,16,32,64]:
    print(f'  N={N:3d}: simulated {sim(N):7.0f} s  (with 0.1 s/job overhead {sim(N,0.1):7.0f} s)')
