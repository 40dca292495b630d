"""Plant one-line bugs in the numeric modules, one at a time, and check that their tests fail.

    python scripts/mutants.py            # every mutant
    python scripts/mutants.py reach-t-1  # the mutants whose name contains one of the words
    python scripts/mutants.py --list     # names only

Each mutant replaces one exact piece of text of one module (it must occur there exactly once)
and runs that module's own test file with pytest (``-x -q``, one torch thread). A mutant is
*killed* when the tests fail, and *survives* when they pass; a survivor that gives the same
results as the original (an equivalent mutant) says why. The module is restored after every
mutant, whatever happens. The result is one line per mutant, with the first failing test; the
exit status is the number of survivors that are not equivalent. This is not part of the default
test suite (it runs a test file once per mutant, about 6 minutes in all on one core);
docs/dev/mutation.md lists the mutants and the tests that kill them.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutant:
    name: str
    module: str  # path from the repository root
    old: str
    new: str
    tests: str  # the module's test file
    equivalent: str = ""  # why no test can kill it (the same results), if so


REACH = "neuromotor/analysis/reach.py"
OPTIM = "neuromotor/optim.py"
LIBRARY = "neuromotor/generalization/library.py"
PROBLEM = "neuromotor/generalization/problem.py"
GRADIENT = "neuromotor/generalization/gradient.py"
TFLOOR = "neuromotor/analysis/trajectory_floor.py"

MUTANTS = [
    # ---------------------------------------------------------------- analysis/reach.py
    Mutant(
        "reach-t-1",
        REACH,
        "final_error_mm=(hand_pos[-1] - targets).norm(dim=-1) / MM,\n"
        "        final_speed_mps=speed[-1],",
        "final_error_mm=(hand_pos[-2] - targets).norm(dim=-1) / MM,\n"
        "        final_speed_mps=speed[-2],",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-r2-scaled",
        REACH,
        "return 1.0 - ss_res / ss_tot",
        "return 1.0 - 0.01 * ss_res / ss_tot",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-r2-mean-all-samples",
        REACH,
        "mean = torch.where(inside, speed, 0.0).sum(0) / n",
        "mean = speed.mean(0)",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-scale-all-samples",
        REACH,
        "scale = covered / torch.where(inside, unit, 0.0).sum(0).clamp_min(1e-30)",
        "scale = covered / unit.sum(0).clamp_min(1e-30)",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-crossing-from-v1",
        REACH,
        "(thr - v0) / torch.where(dv == 0, 1.0, dv)",
        "(thr - v1) / torch.where(dv == 0, 1.0, dv)",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-stopped-off-by-one",
        REACH,
        "stopped = i_end < T1 - 1",
        "stopped = i_end < T1",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-summary-max-for-mean",
        REACH,
        '"mean_final_speed_mps": float(f["final_speed_mps"].mean()),',
        '"mean_final_speed_mps": float(f["final_speed_mps"].max()),',
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-duration-not-extended",
        REACH,
        "duration = (end - onset) / (1.0 - 2.0 * tau_f)",
        "duration = end - onset",
        "tests/test_reach.py",
    ),
    Mutant(
        "reach-plateau-counted-twice",
        REACH,
        "is_max = (mid > v[:, :-2]) & (mid >= v[:, 2:])",
        "is_max = (mid >= v[:, :-2]) & (mid >= v[:, 2:])",
        "tests/test_reach.py",
    ),
    # ---------------------------------------------------------------- optim.py
    Mutant(
        "optim-trials-damping-ignores-multiplier",
        OPTIM,
        "mu = torch.where(accept, mu * mult[k] / opt.decrease, mu * mult.max() * opt.increase)",
        "mu = torch.where(accept, mu / opt.decrease, mu * mult.max() * opt.increase)",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-trials-reject-ignores-multiplier",
        OPTIM,
        "mu = torch.where(accept, mu * mult[k] / opt.decrease, mu * mult.max() * opt.increase)",
        "mu = torch.where(accept, mu * mult[k] / opt.decrease, mu * opt.increase)",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-damping-at-first-iteration",
        OPTIM,
        "            if it > 0:\n                mu = torch.where(accept, mu / opt.decrease",
        "            if it >= 0:\n                mu = torch.where(accept, mu / opt.decrease",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-damping-without-penalty",
        OPTIM,
        "            c = lam + mu * (best_J**2).sum((-1, -2)) / R\n",
        "            c = mu * (best_J**2).sum((-1, -2)) / R\n",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-trials-box-not-applied",
        OPTIM,
        "    x = best_x + dx\n    if lo is not None:\n"
        "        x = torch.minimum(torch.maximum(x, lo), hi)\n    return x",
        "    x = best_x + dx\n    return x",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-accept-ties",
        OPTIM,
        "            accept = L < best_L\n            if best_x is None:",
        "            accept = L <= best_L\n            if best_x is None:",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-damping-per-unknown",
        OPTIM,
        "            c = lam + mu * (best_J**2).sum((-1, -2)) / R\n",
        "            c = lam + mu * (best_J**2).sum((-1, -2)) / P\n",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-dual-form-at-equal-size",
        OPTIM,
        "            if P > R:  # the R x R dual form",
        "            if P >= R:  # the R x R dual form",
        "tests/test_optim.py",
    ),
    Mutant(
        "optim-plain-reject-decreases",
        OPTIM,
        "mu = torch.where(accept, mu / opt.decrease, mu * opt.increase)",
        "mu = torch.where(accept, mu / opt.decrease, mu * opt.decrease)",
        "tests/test_optim.py",
    ),
    # ---------------------------------------------------------------- generalization/library.py
    Mutant(
        "library-affine-uniform-weights",
        LIBRARY,
        "coef, ok = _weighted_lstsq(X, w_k, weight)  # (m, 3, rho)",
        "coef, ok = _weighted_lstsq(X, w_k, torch.ones_like(weight))  # (m, 3, rho)",
        "tests/test_library.py",
    ),
    Mutant(
        "library-weights-inverse-distance",
        LIBRARY,
        "weight = torch.where(valid, 1.0 / s_k.clamp_min(tiny), 0.0)",
        "weight = torch.where(valid, 1.0 / s_k.clamp_min(tiny).sqrt(), 0.0)",
        "tests/test_library.py",
    ),
    Mutant(
        "library-idw-inverse-loss",
        LIBRARY,
        "idw_weights = torch.where(valid, 1.0 / s_k.clamp_min(tiny).sqrt(), 0.0)",
        "idw_weights = torch.where(valid, 1.0 / s_k.clamp_min(tiny), 0.0)",
        "tests/test_library.py",
    ),
    Mutant(
        "library-linear-model-unweighted-centre",
        LIBRARY,
        "w_c = (weight[..., None] * w_k).sum(1) / weight.sum(1, keepdim=True)",
        "w_c = w_k.mean(1)",
        "tests/test_library.py",
    ),
    Mutant(
        "library-linear-model-unweighted-fit",
        LIBRARY,
        "coef, ok = _weighted_lstsq(X, r_k, weight)",
        "coef, ok = _weighted_lstsq(X, r_k, torch.ones_like(weight))",
        "tests/test_library.py",
    ),
    Mutant(
        "library-score-speed-not-squared",
        LIBRARY,
        "self.gamma2_s2 * (self.hand_vel_mps**2).sum(-1)[None, :]",
        "self.gamma2_s2 * self.hand_vel_mps.norm(dim=-1)[None, :]",
        "tests/test_library.py",
    ),
    Mutant(
        "library-step-not-clipped",
        LIBRARY,
        "dw = dw * torch.clamp(reach / norm, max=1.0)[:, None]",
        "dw = dw * torch.clamp(reach / norm, max=2.0)[:, None]",
        "tests/test_library.py",
    ),
    Mutant(
        "library-weights-squared",
        LIBRARY,
        "sw = weight.clamp_min(0).sqrt()[..., None]",
        "sw = weight.clamp_min(0)[..., None]",
        "tests/test_library.py",
    ),
    Mutant(
        "library-score-without-gamma1",
        LIBRARY,
        "return self.gamma1 * d2 + self.gamma2_s2",
        "return d2 + self.gamma2_s2",
        "tests/test_library.py",
    ),
    Mutant(
        "library-weights-not-normalized",
        LIBRARY,
        "weight = weight / weight.max(dim=1, keepdim=True).values  # (m, k), best = 1",
        "weight = weight  # (m, k), best = 1",
        "tests/test_library.py",
        equivalent="weighted least squares and its column-scaled condition number do not change "
        "when every weight of a target is multiplied by one number",
    ),
    # ---------------------------------------------------------------- generalization/problem.py
    Mutant(
        "problem-backward-shift-divided-by-plus-h",
        PROBLEM,
        "J = (dr / torch.diagonal(H, dim1=1, dim2=2)[:, :, None]).transpose(1, 2)",
        "J = (dr / h[None, :, None]).transpose(1, 2)",
        "tests/test_gradient.py",
    ),
    Mutant(
        "problem-backward-shift-not-taken",
        PROBLEM,
        "H = torch.where(over, -H, H)",
        "H = torch.where(over, H, H)",
        "tests/test_gradient.py",
    ),
    Mutant(
        "problem-tangents-interleaved",
        PROBLEM,
        "tangents = torch.eye(rho, dtype=self.dtype, device=self.device).repeat_interleave(B, 0)",
        "tangents = torch.eye(rho, dtype=self.dtype, device=self.device).repeat(B, 1)",
        "tests/test_gradient.py",
    ),
    Mutant(
        "problem-face-inclusive",
        PROBLEM,
        "over = (W[:, None, :] + H) > torch.as_tensor(upper, dtype=torch.float64)",
        "over = (W[:, None, :] + H) >= torch.as_tensor(upper, dtype=torch.float64)",
        "tests/test_gradient.py",
        equivalent="a shift that lands exactly on the face is in the box either way; it only "
        "changes which of two valid one-sided differences is taken, in a measure-zero case",
    ),
    # ---------------------------------------------------------------- generalization/gradient.py
    Mutant(
        "gradient-upper-face-ignored",
        GRADIENT,
        "upper = None if box is None else box[1]",
        "upper = None",
        "tests/test_gradient.py",
    ),
    Mutant(
        "gradient-fd-step-unscaled",
        GRADIENT,
        "step = self.fd_step * stds",
        "step = self.fd_step * stds.max()",
        "tests/test_gradient.py",
    ),
    Mutant(
        "gradient-losses-in-mm2",
        GRADIENT,
        "losses = (res.trial_loss * _MM2).unsqueeze(-1)",
        "losses = res.trial_loss.unsqueeze(-1)",
        "tests/test_gradient.py",
    ),
    # ---------------------------------------------------------------- analysis/trajectory_floor.py
    Mutant(
        "tfloor-effort-gradient-sign",
        TFLOOR,
        "g = g + 0.5 * best_g + lam * best_x",
        "g = g - 0.5 * best_g + lam * best_x",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-effort-negated-in-backward-pass",
        TFLOOR,
        "picked.sum() + effort[R * K :].sum()",
        "picked.sum() - effort[R * K :].sum()",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-effort-gradient-not-halved",
        TFLOOR,
        "g = g + 0.5 * best_g + lam * best_x",
        "g = g + best_g + lam * best_x",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-effort-gradient-of-current-point",
        TFLOOR,
        "best_g = torch.where(accept[:, None], gE, best_g)",
        "best_g = gE",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-dual-form-sign",
        TFLOOR,
        "dx = -(g - (best_J.transpose(-1, -2) @ sol).squeeze(-1)) / c[:, None]",
        "dx = -(g + (best_J.transpose(-1, -2) @ sol).squeeze(-1)) / c[:, None]",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-damping-without-penalty",
        TFLOOR,
        "c = lam + mu * (best_J**2).sum((-1, -2)) / R",
        "c = mu * (best_J**2).sum((-1, -2)) / R",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-curve-with-penalty",
        TFLOOR,
        "loss_m2 = (best_L - lam * (best_x**2).sum(-1)) * MM**2",
        "loss_m2 = best_L * MM**2",
        "tests/test_trajectory_floor.py",
    ),
    Mutant(
        "tfloor-speed-weight-not-rooted",
        TFLOOR,
        "math.sqrt(task.gamma2_s2) * v]",
        "task.gamma2_s2 * v]",
        "tests/test_trajectory_floor.py",
    ),
]


def run(m: Mutant) -> tuple[bool, str, float]:
    """Plant ``m``, run its tests, restore; (killed, the first failing test, seconds)."""
    path = ROOT / m.module
    text = path.read_text()
    if text.count(m.old) != 1:
        raise SystemExit(f"{m.name}: the text to mutate occurs {text.count(m.old)} times")
    t0 = time.perf_counter()
    try:
        path.write_text(text.replace(m.old, m.new))
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
        cmd = [sys.executable, "-m", "pytest", m.tests, "-x", "-q", "-p", "no:cacheprovider",
               "-o", "addopts=", "-m", "not slow"]  # fmt: skip
        done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    finally:
        path.write_text(text)
    failed = re.search(r"^(?:FAILED|ERROR) (\S+)", done.stdout, re.MULTILINE)
    return done.returncode != 0, failed.group(1) if failed else "", time.perf_counter() - t0


def main(argv: list[str]) -> int:
    if "--list" in argv:
        print("\n".join(m.name for m in MUTANTS))
        return 0
    # a terminated run still restores the module it mutated (the finally clause of run)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    chosen = [m for m in MUTANTS if not argv or any(a in m.name for a in argv)]
    survivors = 0
    for m in chosen:
        killed, by, s = run(m)
        survivors += not killed and not m.equivalent
        if killed:
            verdict = f"killed by {by}"
        else:
            verdict = f"equivalent: {m.equivalent}" if m.equivalent else f"SURVIVED {m.tests}"
        print(f"{m.name:42s} {verdict} ({s:.0f} s)", flush=True)
    return survivors


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
