"""How much of a rollout teacher's junction choices can the actors' observation predict?

Usage: python scripts/teacher_fit.py [--check] [--history] TEACHER.csv [...]   (needs numpy)

Reads the CSVs of `mhs-des headroom --junctions --futures M --teacher-out`.
Decisions the teacher could not tell apart (margin 0) are left out. Per
junction it fits a logistic regression (L2, gradient descent) of the
teacher's action on the observation, and then one small MLP on all
junctions together (the observation carries the agent id). Both train on
every seed but one and are scored on the held-out seed, leave-one-seed-out,
weighting each decision by its margin (how much better the teacher's
choice looked). It reports held-out accuracy, plain and margin-weighted,
against always predicting the training majority. Accuracy near the
majority's says the observation does not carry what the teacher decides on.

--history asks the same of what a recurrent actor could remember: each
decision's features become the observation, its change since the same
agent's previous decision, that decision's action, the ticks since it
(more than an actor sees: the observation has no clock), and the change
since the plant's previous junction decision of any agent. The CSV has
every junction decision of each episode in order, so the history is whole.
"""
import csv, sys
import numpy as np

# --check: replace the teacher's actions by a rule the features do carry,
# to see that the fits find what is there: connector 0's load above
# connector 1's, or with --history, connector 0's load risen since the
# agent's previous decision.
check = "--check" in sys.argv
history = "--history" in sys.argv
rows = []
for f in [a for a in sys.argv[1:] if a not in ("--check", "--history")]:
    with open(f) as fh:
        r = csv.reader(fh)
        head = next(r)
        for x in r:
            rows.append(x)
i = {h: k for k, h in enumerate(head)}
obs_cols = [k for h, k in i.items() if h.startswith("obs_")]
jr = [x for x in rows if x[i["class"]] == "junction"]
seed = np.array([int(x[i["seed"]]) for x in jr])
agent = np.array([int(x[i["agent"]]) for x in jr])
act = np.array([int(x[i["action"]]) for x in jr])
base = np.array([int(x[i["base_action"]]) for x in jr])
margin = np.array([float(x[i["value"]]) - float(x[i["runner_up"]]) for x in jr])
X = np.array([[float(x[k]) for k in obs_cols] for x in jr])
n_st = (len(obs_cols) - 1 - len(set(agent))) // 2  # obs: id, In(s), connector loads, Out-In
j0 = 1 + n_st
if check and not history:
    act = (X[:, j0] > X[:, j0 + 1]).astype(int)
    print("check: labels are connector load 0 > connector load 1")
if history:
    tick = np.array([int(x[i["tick"]]) for x in jr])
    own_d = np.zeros_like(X); own_a = np.zeros(len(X)); gap = np.ones(len(X)); any_d = np.zeros_like(X)
    last, prev = {}, {}
    for k in range(len(jr)):  # rows are in episode order, seed by seed
        s_, a_ = seed[k], agent[k]
        if (s_, a_) in last:
            q = last[(s_, a_)]
            own_d[k] = X[k] - X[q]; own_a[k] = act[q]; gap[k] = min((tick[k] - tick[q]) / 100, 1)
        if s_ in prev:
            any_d[k] = X[k] - X[prev[s_]]
        last[(s_, a_)] = k; prev[s_] = k
    X = np.hstack([X, own_d, own_a[:, None], gap[:, None], any_d])
    if check:
        # A rule only the history carries: connector load 0 rose since the
        # agent's previous decision.
        act = (own_d[:, j0] > 0).astype(int)
        print("check: labels are 'connector load 0 rose since this agent's previous decision'")
    print(f"history: {X.shape[1]} features per decision")
print(f"{len(jr)} junction decisions, {len(set(seed))} seeds; teacher differs from the coin at {np.mean(act != base):.1%}; "
      f"ties (margin 0) {np.mean(margin == 0):.1%}; mean margin {margin.mean():.2f} completions")

def fit(X, y, w, lam=1e-2, steps=3000, lr=0.5):
    Xb = np.hstack([X, np.ones((len(X), 1))])
    th = np.zeros(Xb.shape[1])
    for _ in range(steps):
        p = 1 / (1 + np.exp(-Xb @ th))
        g = Xb.T @ ((p - y) * w) / w.sum() + lam * np.r_[th[:-1], 0]
        th -= lr * g
    return th

def pred(th, X):
    return (np.hstack([X, np.ones((len(X), 1))]) @ th > 0).astype(int)

for a in sorted(set(agent)):
    m = (agent == a) & (margin > 0)
    accs, waccs, maj, wmaj = [], [], [], []
    for s in sorted(set(seed)):
        tr, te = m & (seed != s), m & (seed == s)
        if te.sum() == 0 or tr.sum() == 0:
            continue
        w = margin[tr]
        th = fit(X[tr], act[tr], w)
        p = pred(th, X[te])
        ok = p == act[te]
        accs.append(ok.mean()); waccs.append((ok * margin[te]).sum() / margin[te].sum())
        mj = int(np.average(act[tr], weights=w) > 0.5)
        okm = act[te] == mj
        maj.append(okm.mean()); wmaj.append((okm * margin[te]).sum() / margin[te].sum())
    print(f"junction agent {a}: {m.sum()} non-tied decisions, cross {act[m].mean():.1%}; "
          f"held-out accuracy {np.mean(accs):.1%} (majority {np.mean(maj):.1%}), "
          f"margin-weighted {np.mean(waccs):.1%} (majority {np.mean(wmaj):.1%})")

# A small MLP (one hidden layer of 64, tanh, Adam) on all junctions at once
# (the observation carries the agent id), leave-one-seed-out.
def mlp(Xtr, ytr, wtr, Xte, steps=400, h=64, lr=3e-3, seed=0):
    rng = np.random.default_rng(seed)
    d = Xtr.shape[1]
    P = [rng.normal(0, 1 / np.sqrt(d), (d, h)), np.zeros(h), rng.normal(0, 1 / np.sqrt(h), h), np.zeros(1)]
    M = [np.zeros_like(p) for p in P]; V = [np.zeros_like(p) for p in P]
    wn = wtr / wtr.sum()
    for t in range(1, steps + 1):
        H = np.tanh(Xtr @ P[0] + P[1]); z = H @ P[2] + P[3]
        p = 1 / (1 + np.exp(-z)); g = (p - ytr) * wn
        gH = np.outer(g, P[2]) * (1 - H ** 2)
        G = [Xtr.T @ gH, gH.sum(0), H.T @ g, np.array([g.sum()])]
        for k in range(4):
            M[k] = 0.9 * M[k] + 0.1 * G[k]; V[k] = 0.999 * V[k] + 0.001 * G[k] ** 2
            P[k] -= lr * (M[k] / (1 - 0.9 ** t)) / (np.sqrt(V[k] / (1 - 0.999 ** t)) + 1e-8)
    return (np.tanh(Xte @ P[0] + P[1]) @ P[2] + P[3] > 0).astype(int)

m = margin > 0
accs, waccs = [], []
for s in sorted(set(seed)):
    tr, te = m & (seed != s), m & (seed == s)
    p = mlp(X[tr], act[tr], margin[tr], X[te])
    ok = p == act[te]
    accs.append(ok.mean()); waccs.append((ok * margin[te]).sum() / margin[te].sum())
print(f"MLP, all junctions: held-out accuracy {np.mean(accs):.1%}, margin-weighted {np.mean(waccs):.1%}")
