#!/usr/bin/env python3
"""Import cycles between the top-level modules of src/: for each module, the set of crate::X it uses;
prints the two-way pairs and the strongly connected groups. Usage: scripts/module_cycles.py src [--code] [-v]
(--code: ignore // comments, so doc links do not count; -v: print every module's dependencies)."""
import os,re,sys,itertools
src=sys.argv[1]
mods={}
for e in os.listdir(src):
    p=os.path.join(src,e)
    if e.endswith('.rs') and e not in('main.rs','lib.rs'):
        mods.setdefault(e[:-3],[]).append(p)
    elif os.path.isdir(p):
        mods.setdefault(e,[])
for m in list(mods):
    d=os.path.join(src,m)
    if os.path.isdir(d):
        for r,_,fs in os.walk(d):
            for f in fs:
                if f.endswith('.rs'): mods[m].append(os.path.join(r,f))
names=set(mods)
dep={m:set() for m in mods}
pat=re.compile(r'crate::(\w+)')
grp=re.compile(r'crate::\{([^}]*)\}',re.S)
for m,fs in mods.items():
    for f in fs:
        t=open(f).read()
        if '--code' in sys.argv: t=re.sub(r'(?m)//.*$','',t)
        for x in pat.findall(t):
            if x in names and x!=m: dep[m].add(x)
        for g in grp.findall(t):
            for x in re.findall(r'(?:^|[,\s{])(\w+)',g):
                if x in names and x!=m: dep[m].add(x)
# cycles: 2-cycles and SCCs
pairs=sorted({tuple(sorted((a,b))) for a in dep for b in dep[a] if a in dep.get(b,())})
print("two-way pairs:",len(pairs))
for a,b in pairs: print(f"  {a} <-> {b}")
# SCC (Tarjan)
idx={};low={};st=[];on=set();sccs=[];c=[0]
sys.setrecursionlimit(10000)
def sc(v):
    idx[v]=low[v]=c[0];c[0]+=1;st.append(v);on.add(v)
    for w in dep[v]:
        if w not in idx: sc(w);low[v]=min(low[v],low[w])
        elif w in on: low[v]=min(low[v],idx[w])
    if low[v]==idx[v]:
        s=[]
        while True:
            w=st.pop();on.discard(w);s.append(w)
            if w==v:break
        if len(s)>1: sccs.append(sorted(s))
for v in sorted(dep):
    if v not in idx: sc(v)
print("strongly connected groups (cycles):",len(sccs))
for s in sccs: print("  ",", ".join(s))
if '-v' in sys.argv:
    for m in sorted(dep): print(m,'->',' '.join(sorted(dep[m])))
