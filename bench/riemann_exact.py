"""Exact solution of the 1D ideal-gas Riemann problem (Toro 2009, ch. 4), with a sampler;
run as a script: per-particle L1(rho) of a 1D ideal-gas Riemann problem against the exact solution
(Toro 2009, ch. 4), and the signed mean error on the shocked plateau (middle half)."""
import sys, csv, math
def solve(g, L, R):
    rl,ul,pl = L; rr,ur,pr = R
    cl = math.sqrt(g*pl/rl); cr = math.sqrt(g*pr/rr)
    def f(p, rk, pk, ck):
        if p > pk:
            A = 2/((g+1)*rk); B = (g-1)/(g+1)*pk
            return (p-pk)*math.sqrt(A/(p+B))
        return 2*ck/(g-1)*((p/pk)**((g-1)/(2*g))-1)
    lo, hi = 1e-14, 1e9
    for _ in range(400):
        m = math.sqrt(lo*hi)
        if f(m,rl,pl,cl)+f(m,rr,pr,cr)+(ur-ul) > 0: hi = m
        else: lo = m
    ps = math.sqrt(lo*hi)
    us = 0.5*(ul+ur)+0.5*(f(ps,rr,pr,cr)-f(ps,rl,pl,cl))
    return ps, us, cl, cr
def sample(g, L, R, ps, us, cl, cr, s):
    rl,ul,pl = L; rr,ur,pr = R
    q=(g-1)/(g+1)
    if s <= us:
        if ps > pl:
            rs = rl*(ps/pl+q)/(q*ps/pl+1); S = ul - cl*math.sqrt((g+1)/(2*g)*ps/pl+(g-1)/(2*g))
            return (rl,ul,pl) if s < S else (rs,us,ps)
        rs = rl*(ps/pl)**(1/g); cs = cl*(ps/pl)**((g-1)/(2*g))
        if s < ul-cl: return (rl,ul,pl)
        if s > us-cs: return (rs,us,ps)
        u = 2/(g+1)*(cl+(g-1)/2*ul+s); c = 2/(g+1)*(cl+(g-1)/2*(ul-s))
        return (rl*(c/cl)**(2/(g-1)), u, pl*(c/cl)**(2*g/(g-1)))
    if ps > pr:
        rs = rr*(ps/pr+q)/(q*ps/pr+1); S = ur + cr*math.sqrt((g+1)/(2*g)*ps/pr+(g-1)/(2*g))
        return (rr,ur,pr) if s > S else (rs,us,ps)
    rs = rr*(ps/pr)**(1/g); cs = cr*(ps/pr)**((g-1)/(2*g))
    if s > ur+cr: return (rr,ur,pr)
    if s < us+cs: return (rs,us,ps)
    u = 2/(g+1)*(-cr+(g-1)/2*ur+s); c = 2/(g+1)*(cr-(g-1)/2*(ur-s))
    return (rr*(c/cr)**(2/(g-1)), u, pr*(c/cr)**(2*g/(g-1)))
if __name__ == '__main__':
    path, g = sys.argv[1], float(sys.argv[2])
    L = tuple(map(float, sys.argv[3].split(','))); R = tuple(map(float, sys.argv[4].split(',')))
    t = float(sys.argv[5]); x0 = float(sys.argv[6]); win = float(sys.argv[7]); nleft = float(sys.argv[8])
    ps, us, cl, cr = solve(g, L, R)
    rows = [(float(r['x']), float(r['rho'])) for r in csv.DictReader(open(path))]
    errs = []
    for x, rho in rows:
        if abs(x-x0) <= win:
            errs.append(abs(rho - sample(g,L,R,ps,us,cl,cr,(x-x0)/t)[0]))
    l1 = sum(errs)/len(errs)
    # shocked plateau on the right: between contact and right shock (middle half)
    q=(g-1)/(g+1); rr,ur,pr=R
    rsr = rr*(ps/pr+q)/(q*ps/pr+1); Sr = ur + cr*math.sqrt((g+1)/(2*g)*ps/pr+(g-1)/(2*g))
    a, b = x0+us*t, x0+Sr*t; a, b = a+0.25*(b-a), b-0.25*(b-a)
    pl_ = [rho for x, rho in rows if a < x < b]
    bias = (sum(pl_)/len(pl_)/rsr - 1)*100
    print(f"L1(rho) {l1:.4e}  L1*n {l1*nleft:.3f}  plateau[{len(pl_)}] {bias:+.3f} %  (rho* {rsr:.6g})")
