"""Exact gradients through a whole reach in a few hundred large operations (fused BPTT).

Eager autograd through a reach records every operation of 101 preparation steps, 270 execution
steps and 270 plant steps (about 36 000 autograd nodes at batch 8), and replays them one by one
backwards: at the batch sizes of BPTT the time goes into per-operation overhead, not arithmetic.
This module computes the same gradient with three ``torch.autograd.Function`` s whose backward
passes are written out:

- **The recurrent networks** (preparation, eq. (7); execution, eqs. (9)-(11)) have a closed-form
  adjoint. With ``r_k = tanh(x_k)`` and ``x_{k+1} = (1 - a) x_k + a J r_k + c``, the adjoint
  ``lambda_k = dL/dx_k`` obeys

  ``lambda_k = (1 - a) lambda_{k+1} + (1 - r_k^2) * (a J^T lambda_{k+1} + dL/dr_k|_readout)``

  which costs one matrix product and two element-wise operations a step, and the weight
  gradients are sums over time, computed at the end as one matrix product each
  (``dL/dJ = a sum_k lambda_{k+1} r_k^T``).
- **The plant**: the forward pass keeps the arm's state at every step (13 numbers a reach for
  the rigid tendon). The backward pass then evaluates the step's Jacobians
  ``d s_{k+1} / d s_k`` and ``d s_{k+1} / d u_k`` at all T x B (step, reach) pairs at once, by
  reverse-mode autograd of *one* call of the step on a batch of T x B x n samples (a sample's
  step does not depend on the others, so time becomes a batch dimension), and runs the
  adjoint recursion ``lambda_k = g_k + lambda_{k+1} A_k`` as one small batched matrix product
  a step. Any loss on any of the states (the final one for eq. (32), sampled ones for the
  trajectory costs) gets its exact gradient.

The gradient is the exact gradient of the same forward computation (tests compare it with
eager autograd and with finite differences); only the order of floating-point operations
differs. The forward plant rollout can use a compiled chunk of steps (``Arm.compile``), which
is the fastest measured forward at small batch (docs/performance.md).

Only noise-free preparations are fused (BPTT's rollouts); node perturbation never
differentiates.
"""

from __future__ import annotations

import torch

from .networks import rate
from .plant.arm import Arm, ArmState

__all__ = ["fused_prepare", "fused_execute", "fused_states", "step_jacobians", "JACOBIAN_LANES"]

JACOBIAN_LANES = 1 << 18
"""At most this many (sample x output) lanes per call of the step when evaluating the plant's
Jacobians; longer rollouts or larger batches are done in time blocks (memory stays bounded)."""


# ---------------------------------------------------------------------- networks
class _Prepare(torch.autograd.Function):
    """``x(steps)`` of ``x_{t+1} = (1 - a) x_t + c + r_t (a J)^T``, ``x_0 = 0``,
    ``r_t = tanh(x_t)``."""

    @staticmethod
    def forward(ctx, c: torch.Tensor, J: torch.Tensor, alpha: float, steps: int):
        aJT = (alpha * J.T).contiguous()
        R = torch.empty((steps, *c.shape), dtype=c.dtype, device=c.device)
        x = torch.zeros_like(c)
        for t in range(steps):
            r = rate(x, out=R[t])
            x = torch.addmm(torch.add(c, x, alpha=1.0 - alpha), r, aJT)
        ctx.save_for_backward(R, J)
        ctx.alpha = alpha
        return x

    @staticmethod
    def backward(ctx, g: torch.Tensor):
        R, J = ctx.saved_tensors
        a = ctx.alpha
        steps = R.shape[0]
        D = 1.0 - R * R  # tanh' at every step
        aJ = a * J
        need_J = ctx.needs_input_grad[1]
        lams = torch.empty_like(R) if need_J else None  # lambda_{t+1} for t = 0..steps-1
        lam = g.contiguous()
        g_c = torch.zeros_like(lam)
        for t in range(steps - 1, -1, -1):
            if need_J:
                lams[t] = lam
            g_c += lam
            dr = lam @ aJ  # (a J)^T lambda, batch-first
            lam = torch.addcmul(lam * (1.0 - a), dr, D[t])
        g_J = None
        if need_J:
            n = R.shape[-1]
            g_J = a * (lams.reshape(-1, n).T @ R.reshape(-1, n))
        return g_c, g_J, None, None


class _Execute(torch.autograd.Function):
    """Excitations ``z_k = clip(V tanh(x_k), 0, 1)`` of the autonomous eq. (9) from ``x_0``."""

    @staticmethod
    def forward(ctx, x0, J, b, V, alpha: float, steps: int):
        aJT = (alpha * J.T).contiguous()
        ab = alpha * b
        VT = V.T.contiguous()
        B, N = x0.shape
        R = torch.empty((steps, B, N), dtype=x0.dtype, device=x0.device)
        Y = torch.empty((steps, B, V.shape[0]), dtype=x0.dtype, device=x0.device)
        x = x0
        for k in range(steps):
            r = rate(x, out=R[k])
            torch.mm(r, VT, out=Y[k])
            x = torch.addmm(torch.add(ab, x, alpha=1.0 - alpha), r, aJT)
        ctx.save_for_backward(R, Y, J, V)
        ctx.alpha = alpha
        return torch.clamp(Y, 0.0, 1.0)

    @staticmethod
    def backward(ctx, g_z: torch.Tensor):
        R, Y, J, V = ctx.saved_tensors
        a = ctx.alpha
        steps, B, N = R.shape
        m = g_z * ((Y >= 0.0) & (Y <= 1.0))  # clamp passes the gradient where it did not clip
        H = m @ V  # dL/dr_k through the readout, all k at once
        D = 1.0 - R * R
        aJ = a * J
        need_w = ctx.needs_input_grad[1] or ctx.needs_input_grad[2]
        lams = torch.empty_like(R) if need_w else None  # lambda_{k+1}
        lam = torch.zeros((B, N), dtype=R.dtype, device=R.device)  # x_T feeds nothing
        for k in range(steps - 1, -1, -1):
            if need_w:
                lams[k] = lam
            dr = torch.addmm(H[k], lam, aJ)
            lam = torch.addcmul(lam * (1.0 - a), dr, D[k])
        g_J = g_b = g_V = None
        if ctx.needs_input_grad[1]:
            g_J = a * (lams.reshape(-1, N).T @ R.reshape(-1, N))
        if ctx.needs_input_grad[2]:
            g_b = a * lams.sum((0, 1))
        if ctx.needs_input_grad[3]:
            g_V = m.reshape(-1, m.shape[-1]).T @ R.reshape(-1, N)
        return lam, g_J, g_b, g_V, None, None


def fused_prepare(prep_net, u: torch.Tensor, steps: int | None = None) -> torch.Tensor:
    """``prep_net.final_state(u)`` (noise-free) with the fused adjoint: x_e(0) (batch, N).

    Args:
        prep_net: a ``PreparationRNN`` or ``OneRNN``.
        u: (batch, M) preparation input.
        steps: preparation updates (101 by default).
    """
    from .networks import PREPARATION_STEPS, _check_tensor

    J, B, b = prep_net.J_p, prep_net.B_p, prep_net.b_p
    u = _check_tensor(u, "u", (None, B.shape[1]), J)
    steps = PREPARATION_STEPS if steps is None else int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    a = prep_net.alpha
    c = a * torch.addmm(b, u, B.T)  # the constant drive, eq. (7)
    return _Prepare.apply(c, J, a, steps)


def fused_execute(exec_net, x0: torch.Tensor, steps: int) -> torch.Tensor:
    """``exec_net.excitations(x0, steps)`` with the fused adjoint: z (steps, batch, d)."""
    from .networks import _check_tensor

    J, b, V = exec_net._execution_weights()
    x0 = _check_tensor(x0, "x0", (None, exec_net.n_neurons), J)
    if int(steps) != steps or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    return _Execute.apply(x0, J, b, V, exec_net.alpha, int(steps))


# ---------------------------------------------------------------------- plant
def _tensors(state: ArmState) -> list[torch.Tensor]:
    out = [state.q, state.qd, state.activation]
    return out + ([] if state.fiber_length is None else [state.fiber_length])


def _as_state(parts) -> ArmState:
    return ArmState(*parts) if len(parts) == 4 else ArmState(*parts, None)


def _structured(arm: Arm) -> bool:
    """Whether the step has the structure that ``_structured_jacobians`` exploits: a rigid
    tendon (no fibre state), semi-implicit Euler, one sub-step."""
    from .plant.integrators import SemiImplicitEuler

    return (
        not arm.tendon.has_state and type(arm.integrator) is SemiImplicitEuler and arm.substeps == 1
    )


def step_jacobians(
    arm: Arm,
    states: tuple[torch.Tensor, ...],
    u: torch.Tensor,
    max_lanes: int = JACOBIAN_LANES,
    structured: bool | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Jacobians of one plant step at many independent (state, excitation) pairs.

    Args:
        arm: the plant.
        states: the state fields ``(q, qd, activation[, fiber_length])``, each (S, width).
        u: (S, 9) excitations.
        max_lanes: at most this many sample x output lanes per call of the step.
        structured: use the structure of the default step (rigid tendon, semi-implicit Euler,
            one sub-step: ``u`` enters only the activation update, which is element-wise per
            muscle), which needs 3 backward passes instead of one per state component; None:
            whenever the arm has that structure. False: the generic path (any tendon,
            integrator and sub-steps), one backward pass per state component.

    Returns:
        A: (S, n, n) with ``A[s, i, j] = d next_i / d state_j`` (fields concatenated in the
        order above, n their total width); Bu: (S, n, 9), ``d next_i / d u_j``.
    """
    if structured is None:
        structured = _structured(arm)
    elif structured and not _structured(arm):
        raise ValueError(
            "structured=True needs a rigid tendon, semi-implicit Euler and substeps=1, got "
            f"{type(arm.tendon).__name__}, {type(arm.integrator).__name__}, "
            f"substeps={arm.substeps}"
        )
    S = u.shape[0]
    widths = [x.shape[-1] for x in states]
    n = sum(widths)
    X = torch.cat(states, -1)
    A = torch.zeros((S, n, n), dtype=u.dtype, device=u.device)
    Bu = torch.zeros((S, n, u.shape[-1]), dtype=u.dtype, device=u.device)
    n_out = 3 if structured else n
    block = max(1, max_lanes // n_out)
    for lo in range(0, S, block):
        hi = min(S, lo + block)
        fill = _structured_jacobians if structured else _generic_jacobians
        fill(arm, X[lo:hi], u[lo:hi], widths, A[lo:hi], Bu[lo:hi])
    return A, Bu


def _generic_jacobians(arm, X, U, widths, A, Bu) -> None:
    """One reverse pass per output component of the whole step, vectorized (vmap)."""
    n = X.shape[-1]
    with torch.enable_grad():
        Xb = X.detach().clone().requires_grad_(True)
        Ub = U.detach().clone().requires_grad_(True)
        nxt = arm._step(_as_state(list(Xb.split(widths, -1))), Ub)[0]
        out = torch.cat(_tensors(nxt), -1)
        eye = torch.eye(n, dtype=X.dtype, device=X.device)
        cot = eye[:, None, :].expand(n, X.shape[0], n)
        gX, gU = torch.autograd.grad(out, (Xb, Ub), cot, is_grads_batched=True)
    A.copy_(gX.transpose(0, 1))
    Bu.copy_(gU.transpose(0, 1))


def _structured_core(arm: Arm, widths: list[int]):
    """``(X, U) -> (gX, gU)``: the three reverse passes of ``_structured_jacobians`` by
    ``torch.func`` (vjp, vectorized over the cotangents), the form that ``torch.compile``
    traces; gX (3, m, n), gU (3, m, M)."""

    def core(X: torch.Tensor, U: torch.Tensor):
        _, vjp = torch.func.vjp(lambda X, U: _rates(arm, widths, X, U), X, U)
        return torch.func.vmap(vjp)(_cotangents(X, U))

    return core


def _rates(arm: Arm, widths: list[int], X: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
    """(m, 2 + M): ``qdd`` and ``da/dt`` of the step's derivative at states X, excitations U."""
    d, _ = arm._derivative(_as_state(list(X.split(widths, -1))), U)
    return torch.cat([d.qd, d.activation], -1)


def _cotangents(X: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
    """(3, m, 2 + M): one-hot on each ``qdd`` component, then ones on every ``da/dt``."""
    cot = torch.zeros((3, X.shape[0], 2 + U.shape[-1]), dtype=X.dtype, device=X.device)
    cot[0, :, 0] = 1.0
    cot[1, :, 1] = 1.0
    cot[2, :, 2:] = 1.0
    return cot


_CORES: dict = {}


def _compiled_core(arm: Arm, widths: list[int]):
    """The compiled ``_structured_core`` of a compiled arm (``Arm.compile``), else None."""
    if arm._compiled is None:
        return None
    key = id(arm)
    if key not in _CORES:
        from .plant.arm import _input_guards_only
        from .plant.compile_cache import use_persistent_cache

        use_persistent_cache()
        fast = torch.compile(
            _structured_core(arm, widths),
            dynamic=False,
            options={"guard_filter_fn": _input_guards_only},
        )
        _CORES[key] = (arm, fast)  # the arm kept alive with its entry (ids are not reused)
    return _CORES[key][1]


def _structured_jacobians(arm, X, U, widths, A, Bu) -> None:
    """The step ``qd' = qd + h qdd(q, qd, a)``, ``q' = q + h qd'``, ``a' = a + h f(u, a)`` with
    ``f`` element-wise per muscle: the Jacobian of ``qdd`` (2 reverse passes) and the diagonals
    of ``df/da`` and ``df/du`` (one reverse pass with a cotangent of ones) give all of it. A
    compiled arm computes the passes with the compiled ``_structured_core``."""
    h = arm.dt
    M = U.shape[-1]
    fast = _compiled_core(arm, widths)
    gX = None
    if fast is not None:
        try:
            with torch.no_grad():
                gX, gU = fast(X, U)
        except Exception as exc:  # noqa: BLE001 - any compiler failure falls back
            _warn_compile_failed("the plant's step Jacobians", exc, "computing them eagerly")
            _CORES[id(arm)] = (arm, None)
    if gX is None:
        with torch.enable_grad():
            Xb = X.detach().clone().requires_grad_(True)
            Ub = U.detach().clone().requires_grad_(True)
            out = _rates(arm, widths, Xb, Ub)
            gX, gU = torch.autograd.grad(out, (Xb, Ub), _cotangents(X, U), is_grads_batched=True)
    n = X.shape[-1]
    J_qdd = gX[:2].transpose(0, 1)  # (m, 2, n): d qdd / d (q, qd, a)
    dfa = gX[2, :, 4:]  # (m, M): d f_j / d a_j
    dfu = gU[2]  # (m, M): d f_j / d u_j
    eye = torch.eye(n, dtype=X.dtype, device=X.device)
    A[:, 2:4] = eye[2:4] + h * J_qdd  # qd' = qd + h qdd
    A[:, 0:2] = eye[0:2] + h * A[:, 2:4]  # q' = q + h qd'
    idx = torch.arange(M, device=X.device)
    A[:, 4 + idx, 4 + idx] = 1.0 + h * dfa  # a' = a + h f(u, a)
    Bu[:, 4 + idx, idx] = h * dfu


def _states_forward(arm: Arm, s0: list[torch.Tensor], u: torch.Tensor) -> list[torch.Tensor]:
    """Every state of the rollout, no autograd: each field (T + 1, B, width)."""
    T = u.shape[0]
    out = [torch.empty((T + 1, *x.shape), dtype=x.dtype, device=x.device) for x in s0]
    for o, x in zip(out, s0, strict=True):
        o[0] = x
    runner = _compiled_runner(arm, u)
    t = 0
    s = list(s0)
    if runner is not None:
        K, fast = runner
        while t + K <= T:
            try:
                seq = fast(*s, u[t : t + K])
            except Exception as exc:  # noqa: BLE001 - any compiler failure falls back
                _compile_failed(arm, exc)
                break
            for o, y in zip(out, seq, strict=True):
                o[t + 1 : t + K + 1] = y
            s = [y[-1] for y in seq]
            t += K
    for k in range(t, T):
        s = _tensors(arm._step(_as_state(s), u[k])[0])
        for o, y in zip(out, s, strict=True):
            o[k + 1] = y
    return out


_RUNNERS: dict = {}


def _warn_compile_failed(what: str, exc: Exception, instead: str) -> None:
    """The one-line warning of a compiled path that failed and falls back to eager."""
    import warnings

    first = (str(exc).strip().splitlines() or [""])[0][:200]
    warnings.warn(
        f"torch.compile of {what} failed ({type(exc).__name__}: {first}); {instead}",
        stacklevel=4,
    )


def _compile_failed(arm: Arm, exc: Exception) -> None:
    _warn_compile_failed("the fused rollout", exc, "running its forward eagerly")
    _RUNNERS[id(arm)] = None


def _compiled_runner(arm: Arm, u: torch.Tensor):
    """The compiled K-step forward that returns every state, when the arm is compiled
    batch-first (``Arm.compile``), else None (eager steps)."""
    c = arm._compiled
    if c is None or c.layout != "batch-first":
        return None
    key = id(arm)
    if key in _RUNNERS:
        hit = _RUNNERS[key]
        return None if hit is None else hit[1]
    from .plant.arm import _input_guards_only
    from .plant.compile_cache import use_persistent_cache

    K = c.chunk_steps
    use_persistent_cache()

    def chunk(*args):
        *s, uk = args
        seqs = [[] for _ in s]
        for k in range(K):
            s = _tensors(arm._step(_as_state(s), uk[k])[0])
            for acc, y in zip(seqs, s, strict=True):
                acc.append(y)
        return tuple(torch.stack(acc) for acc in seqs)

    fast = torch.compile(chunk, dynamic=False, options={"guard_filter_fn": _input_guards_only})
    _RUNNERS[key] = (arm, (K, fast))  # the arm kept alive with its entry (ids are not reused)
    return K, fast


class _States(torch.autograd.Function):
    """Every state of ``arm.rollout(state0, u)`` with the batched-Jacobian adjoint."""

    @staticmethod
    def forward(ctx, arm: Arm, u: torch.Tensor, *s0: torch.Tensor):
        out = _states_forward(arm, list(s0), u)
        ctx.arm = arm
        ctx.save_for_backward(u, *out)
        return tuple(out)

    @staticmethod
    def backward(ctx, *g_out):
        u, *states = ctx.saved_tensors
        T, B, M = u.shape
        widths = [x.shape[-1] for x in states]
        n = sum(widths)
        pairs = zip(states, g_out, strict=True)
        g = torch.cat([torch.zeros_like(x) if gx is None else gx for x, gx in pairs], -1)
        A, Bu = step_jacobians(
            ctx.arm, tuple(x[:-1].reshape(T * B, -1) for x in states), u.reshape(T * B, M)
        )
        A = A.view(T, B, n, n)
        lams = torch.empty((T, B, 1, n), dtype=u.dtype, device=u.device)  # lambda_{k+1}
        lam = g[T].unsqueeze(1)  # (B, 1, n)
        for k in range(T - 1, -1, -1):
            lams[k] = lam
            lam = torch.baddbmm(g[k].unsqueeze(1), lam, A[k])
        g_u = (lams.view(T * B, 1, n) @ Bu).view(T, B, M)
        return (None, g_u, *lam.squeeze(1).split(widths, -1))


def fused_states(arm: Arm, state0: ArmState, u: torch.Tensor) -> ArmState:
    """Every state of the rollout from ``state0`` under ``u`` (T, B, 9), differentiable.

    Returns:
        ``ArmState`` whose fields are (T + 1, B, width) stacks, index 0 the start and T the
        end (the same states as ``arm.rollout(state0, u)``'s trajectory, to rounding).
    """
    B, M = state0.batch_size, arm.n_muscles
    if not torch.is_tensor(u) or u.ndim != 3 or u.shape[1:] != (B, M):
        shape = tuple(u.shape) if torch.is_tensor(u) else type(u)
        raise ValueError(f"u must have shape (T, {B}, {M}), got {shape}")
    if not torch.isfinite(u).all() or (u < 0).any() or (u > 1).any():
        bad = u[~(torch.isfinite(u) & (u >= 0) & (u <= 1))].flatten()[:3].tolist()
        raise ValueError(f"excitations must be finite and in [0, 1], got values like {bad}")
    parts = _States.apply(arm, u, *_tensors(state0))
    return _as_state(list(parts))
