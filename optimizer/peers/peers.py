#!/usr/bin/env python3
"""The open BO libraries on slimdog's quality suite (same functions, bounds, budget and seeds as
`optimizer bench-quality`), one JSON line per run, for `table.py`.

    python3 optimizer/peers/peers.py --setup                 # make the venv, install the peers
    python3 optimizer/peers/peers.py --peers all --seeds 20 --out peers.jsonl

The peers, CPU only, each with its library's defaults except the budget:
  bayesian-optimization  BayesianOptimization.maximize (its default acquisition), 5 random points
  scikit-optimize        gp_minimize, acq_func="gp_hedge" (its default), its default initial points
  optuna                 TPESampler (its defaults)
  botorch                SingleTaskGP (its default priors), qLogExpectedImprovement (q = 1),
                         optimize_acqf(num_restarts=10, raw_samples=512), 5 scrambled Sobol points
Regret is measured on the noiseless function at the recommendation: each library's own, the
best observed point. Noise: numpy's default_rng, seeded per run (not the Rust stream: the same
distribution, not the same draws). Time per suggestion (wall, and CPU of the main thread: torch
and BLAS are held to one thread) excludes the function's own time.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

PEER_PACKAGES = ["bayesian-optimization", "scikit-optimize", "optuna", "botorch"]
HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_VENV = os.path.join(HERE, ".venv")


def setup(venv):
    if not os.path.exists(os.path.join(venv, "bin", "python")):
        subprocess.check_call([sys.executable, "-m", "venv", venv])
    pip = os.path.join(venv, "bin", "pip")
    subprocess.check_call([pip, "install", "--quiet"] + PEER_PACKAGES)
    subprocess.check_call([pip, "list"])


# ---- the suite (as optimizer/src/bench.rs) ----

def branin(x):
    b = 5.1 / (4 * math.pi ** 2)
    c = 5 / math.pi
    t = 1 / (8 * math.pi)
    return (x[1] - b * x[0] ** 2 + c * x[0] - 6) ** 2 + 10 * (1 - t) * math.cos(x[0]) + 10


def six_hump_camel(x):
    a, b = x
    return (4 - 2.1 * a * a + a ** 4 / 3) * a * a + a * b + (-4 + 4 * b * b) * b * b


H3A = [[3.0, 10, 30], [0.1, 10, 35], [3.0, 10, 30], [0.1, 10, 35]]
H3P = [[0.3689, 0.1170, 0.2673], [0.4699, 0.4387, 0.7470], [0.1091, 0.8732, 0.5547],
       [0.0381, 0.5743, 0.8828]]
H6A = [[10, 3, 17, 3.5, 1.7, 8], [0.05, 10, 17, 0.1, 8, 14], [3, 3.5, 1.7, 10, 17, 8],
       [17, 8, 0.05, 10, 0.1, 14]]
H6P = [[0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
       [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
       [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
       [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381]]
HALPHA = [1.0, 1.2, 3.0, 3.2]


def hartmann(a, p, x):
    return -sum(HALPHA[i] * math.exp(-sum(a[i][j] * (x[j] - p[i][j]) ** 2 for j in range(len(x))))
                for i in range(4))


def rosenbrock(x):
    return sum(100 * (x[i + 1] - x[i] ** 2) ** 2 + (1 - x[i]) ** 2 for i in range(len(x) - 1))


def ackley(x):
    n = len(x)
    s2 = sum(v * v for v in x) / n
    sc = sum(math.cos(2 * math.pi * v) for v in x) / n
    return -20 * math.exp(-0.2 * math.sqrt(s2)) - math.exp(sc) + 20 + math.e


def michalewicz(x):
    return -sum(math.sin(v) * math.sin((i + 1) * v * v / math.pi) ** 20 for i, v in enumerate(x))


def levy(x):
    w = [1 + (v - 1) / 4 for v in x]
    s = math.sin(math.pi * w[0]) ** 2
    for wi in w[:-1]:
        s += (wi - 1) ** 2 * (1 + 10 * math.sin(math.pi * wi + 1) ** 2)
    return s + (w[-1] - 1) ** 2 * (1 + math.sin(2 * math.pi * w[-1]) ** 2)


def styblinski_tang(x):
    return 0.5 * sum(v ** 4 - 16 * v * v + 5 * v for v in x)


SUITE = [
    ("Branin", [(-5, 10), (0, 15)], 0.397887357729738, branin, 0.0),
    ("SixHumpCamel", [(-3, 3), (-2, 2)], -1.031628453489877, six_hump_camel, 0.0),
    ("Hartmann3", [(0, 1)] * 3, -3.862782147820756, lambda x: hartmann(H3A, H3P, x), 0.0),
    ("Rosenbrock4", [(-5, 10)] * 4, 0.0, rosenbrock, 0.0),
    ("Ackley5", [(-32.768, 32.768)] * 5, 0.0, ackley, 0.0),
    ("Michalewicz5", [(0, math.pi)] * 5, -4.687658, michalewicz, 0.0),
    ("Hartmann6", [(0, 1)] * 6, -3.32236801141551, lambda x: hartmann(H6A, H6P, x), 0.0),
    ("Levy8", [(-10, 10)] * 8, 0.0, levy, 0.0),
    ("StyblinskiTang10", [(-5, 5)] * 10, -391.6616570377142, styblinski_tang, 0.0),
    ("Branin+noise", [(-5, 10), (0, 15)], 0.397887357729738, branin, 2.0),
    ("Hartmann6+noise", [(0, 1)] * 6, -3.32236801141551, lambda x: hartmann(H6A, H6P, x), 0.1),
]


class Counted:
    """The objective with noise, timing its own calls and keeping the best observed point."""

    def __init__(self, f, noise, seed):
        import numpy as np
        self.f = f
        self.noise = noise
        self.rng = np.random.default_rng(seed ^ 0x6E6F69736521)
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self.best = (math.inf, None)
        self.calls = 0

    def __call__(self, x):
        t0 = time.perf_counter()
        c0 = time.thread_time()
        x = [float(v) for v in x]
        y = self.f(x) + (self.noise * float(self.rng.normal()) if self.noise > 0 else 0.0)
        self.calls += 1
        if y < self.best[0]:
            self.best = (y, x)
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.thread_time() - c0
        return y


def run_bayes_opt(bounds, obj, budget, seed):
    from bayes_opt import BayesianOptimization
    names = [f"x{i}" for i in range(len(bounds))]
    opt = BayesianOptimization(f=lambda **kw: -obj([kw[n] for n in names]),
                               pbounds={n: b for n, b in zip(names, bounds)},
                               random_state=seed, verbose=0, allow_duplicate_points=True)
    opt.maximize(init_points=5, n_iter=budget - 5)


def run_skopt(bounds, obj, budget, seed):
    from skopt import gp_minimize
    gp_minimize(obj, [tuple(map(float, b)) for b in bounds], n_calls=budget, random_state=seed,
                acq_func="gp_hedge")


def run_optuna(bounds, obj, budget, seed):
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=seed))
    study.optimize(lambda t: obj([t.suggest_float(f"x{i}", lo, hi)
                                  for i, (lo, hi) in enumerate(bounds)]), n_trials=budget)


def run_botorch(bounds, obj, budget, seed):
    import torch
    from botorch.acquisition.logei import qLogExpectedImprovement
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood
    torch.manual_seed(seed)
    d = len(bounds)
    lo = torch.tensor([b[0] for b in bounds], dtype=torch.double)
    hi = torch.tensor([b[1] for b in bounds], dtype=torch.double)
    unit = torch.stack([torch.zeros(d, dtype=torch.double), torch.ones(d, dtype=torch.double)])
    sobol = torch.quasirandom.SobolEngine(d, scramble=True, seed=seed)
    xs = sobol.draw(5).to(torch.double)
    ys = [-obj((lo + (hi - lo) * x).tolist()) for x in xs]
    while len(ys) < budget:
        train_y = torch.tensor(ys, dtype=torch.double).unsqueeze(-1)
        model = SingleTaskGP(xs, train_y, input_transform=Normalize(d),
                             outcome_transform=Standardize(1))
        fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        acq = qLogExpectedImprovement(model, best_f=train_y.max())
        cand, _ = optimize_acqf(acq, bounds=unit, q=1, num_restarts=10, raw_samples=512)
        x = cand.detach()[0]
        xs = torch.cat([xs, x.unsqueeze(0)])
        ys.append(-obj((lo + (hi - lo) * x).tolist()))


PEERS = {
    "bayesian-optimization": run_bayes_opt,
    "scikit-optimize gp_hedge": run_skopt,
    "optuna TPE": run_optuna,
    "botorch qLogEI": run_botorch,
}
SHORT = {"bayes-opt": "bayesian-optimization", "skopt": "scikit-optimize gp_hedge",
         "optuna": "optuna TPE", "botorch": "botorch qLogEI"}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--setup", action="store_true", help="make the venv and install the peers")
    ap.add_argument("--venv", default=DEFAULT_VENV)
    ap.add_argument("--peers", default="all", help="comma list of bayes-opt, skopt, optuna, botorch")
    ap.add_argument("--functions", default="all")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--budget", type=int, default=60)
    ap.add_argument("--out", default="peers.jsonl")
    args = ap.parse_args()
    if args.setup:
        setup(args.venv)
        return
    if os.path.realpath(sys.prefix) != os.path.realpath(args.venv) and os.path.exists(
            os.path.join(args.venv, "bin", "python")):
        os.execv(os.path.join(args.venv, "bin", "python"), [os.path.join(args.venv, "bin", "python")] + sys.argv)
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    peers = list(PEERS) if args.peers == "all" else [SHORT.get(p, p) for p in args.peers.split(",")]
    funcs = [s for s in SUITE if args.functions == "all" or s[0] in args.functions.split(",")]
    from importlib.metadata import version
    versions = {p: version(p) for p in PEER_PACKAGES}
    print(json.dumps({"versions": versions, "python": sys.version.split()[0]}), file=sys.stderr)
    with open(args.out, "a") as out:
        for name, bounds, minimum, f, noise in funcs:
            for peer in peers:
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    obj = Counted(f, noise, seed)
                    t0 = time.perf_counter()
                    c0 = time.thread_time()
                    PEERS[peer](bounds, obj, args.budget, seed)
                    total = time.perf_counter() - t0
                    cpu = time.thread_time() - c0
                    regret = f(obj.best[1]) - minimum
                    row = {"peer": peer, "function": name, "seed": seed, "regret": regret,
                           "seconds_per_suggestion": (total - obj.seconds) / max(obj.calls, 1),
                           "cpu_seconds_per_suggestion": (cpu - obj.cpu_seconds) / max(obj.calls, 1),
                           "evaluations": obj.calls, "version": versions.get(peer.split()[0], "")}
                    out.write(json.dumps(row) + "\n")
                    out.flush()
                    print(f"{name} {peer} seed {seed}: regret {regret:.4g}, "
                          f"{row['seconds_per_suggestion'] * 1e3:.0f} ms/suggestion", file=sys.stderr)


if __name__ == "__main__":
    main()
