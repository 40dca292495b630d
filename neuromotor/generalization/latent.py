"""The latent space of learned initial states: PCA of the execution network's x_e(0).

Section III-C of the paper builds a rho-dimensional latent space from the n learned initial
states ``s_i`` (the noise-free ``x_p(t1) = x_e(0)`` of the learned targets):

- mean ``s_bar = mean_i s_i`` (eq. 18),
- covariance ``C = sum_i (s_i - s_bar)(s_i - s_bar)^T / (n - 1)`` (eq. 19),
- ``V = [e_1, ..., e_rho]``, the orthonormal eigenvectors of the rho largest eigenvalues,
- latent coordinates of the learned states ``W = V^T (S - s_bar)`` (eq. 20),
- reconstruction ``s = V w + s_bar`` (eqs. 24 and 31).

Normalization. The paper indexes the states ``s_0 .. s_n`` (n + 1 of them) and divides the
covariance by n, i.e. by (number of states - 1): this is the usual unbiased sample covariance,
which is what is implemented here with ``n`` = the number of states. The normalization only
scales the eigenvalues; the eigenvectors, coordinates and reconstructions do not depend on it.

Batch-first layout. States are rows: ``states`` is ``(n, N)`` and the stored coordinates ``W``
are ``(n, rho)`` (the transpose of the paper's ``W``); ``V`` is ``(N, rho)`` as in the paper.

Dimension limit. ``rho`` may be at most ``n`` (and at most ``N``). ``n`` centred states span at
most ``n - 1`` dimensions, so for ``rho = n`` the last eigenvalue is zero and its eigenvector is
some unit vector orthogonal to the others (not unique); the learned states are still
reconstructed exactly, and their coordinate along that direction is zero up to round-off.
Eigenvectors of repeated eigenvalues are likewise defined only up to a rotation inside their
eigenspace.

Sign convention. Each eigenvector is flipped so that its component of largest magnitude is
positive (the first such component on ties), which makes ``fit`` deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["LatentSpace"]


def _check_states(states: torch.Tensor, name: str) -> None:
    if not isinstance(states, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape (n, N), got {type(states)!r}")
    if states.ndim != 2:
        raise ValueError(f"{name} must have shape (n, N), got shape {tuple(states.shape)}")
    if not torch.is_floating_point(states):
        raise ValueError(f"{name} must be a floating-point tensor, got dtype {states.dtype}")
    if not torch.isfinite(states).all():
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")


def _fix_signs(vectors: torch.Tensor) -> torch.Tensor:
    """Flip each column so that its largest-magnitude component is positive."""
    idx = vectors.abs().argmax(dim=0)  # first index on ties
    signs = torch.sign(vectors.gather(0, idx[None, :]))
    signs = torch.where(signs == 0, torch.ones_like(signs), signs)
    return vectors * signs


@dataclass(frozen=True, eq=False)
class LatentSpace:
    """A rho-dimensional PCA latent space of learned initial states (eqs. 18-20, 24, 31).

    Build it with `LatentSpace.fit`. All tensors share one dtype and device (those of the
    states given to ``fit``).

    Attributes:
        mean: (N,) mean initial state ``s_bar`` (eq. 18).
        V: (N, rho) orthonormal eigenvectors of the covariance (eq. 19), by descending eigenvalue.
        W: (n, rho) latent coordinates of the learned states, row i = ``V^T (s_i - s_bar)``
            (eq. 20, transposed to batch-first).
        eigenvalues: (rho,) the rho largest covariance eigenvalues, descending.
        total_variance: () trace of the covariance (sum of all its eigenvalues).
    """

    mean: torch.Tensor
    V: torch.Tensor
    W: torch.Tensor
    eigenvalues: torch.Tensor
    total_variance: torch.Tensor

    @classmethod
    def fit(cls, states: torch.Tensor, rho: int = 2) -> LatentSpace:
        """Fit the latent space to learned initial states (eqs. 18-20).

        The decomposition is computed in float64 (SVD of the centred states) and stored in the
        dtype of ``states``.

        Args:
            states: (n, N) learned initial states ``s_i``, one per row; n >= 2.
            rho: latent dimension, 1 <= rho <= min(n, N).

        Returns:
            The fitted `LatentSpace`.

        Raises:
            ValueError: if ``states`` is not a finite (n, N) float tensor with n >= 2, or if
                ``rho`` is not an integer in [1, min(n, N)].
        """
        _check_states(states, "states")
        n, N = states.shape
        if n < 2:
            raise ValueError(f"need at least 2 learned states to build a latent space, got n={n}")
        if isinstance(rho, bool) or not isinstance(rho, int) or rho < 1:
            raise ValueError(f"rho must be a positive integer, got rho={rho!r}")
        if rho > n:
            raise ValueError(
                f"rho={rho} is larger than the number of learned states n={n}; "
                f"choose 1 <= rho <= {min(n, N)}"
            )
        if rho > N:
            raise ValueError(
                f"rho={rho} is larger than the state dimension N={N}; choose 1 <= rho <= {N}"
            )
        S = states.detach().to(torch.float64)
        s_bar = S.mean(dim=0)  # eq. (18)
        S_c = S - s_bar  # columns of S-bar in the paper, here rows
        # eq. (19): C = S_c^T S_c / (n - 1); its eigenvectors are the right singular vectors of S_c
        _, sing, Vh = torch.linalg.svd(S_c, full_matrices=False)
        eigenvalues = sing[:rho] ** 2 / (n - 1)
        V = _fix_signs(Vh[:rho].T.contiguous())
        W = S_c @ V  # eq. (20), batch-first
        total_variance = (S_c**2).sum() / (n - 1)
        out = {"dtype": states.dtype, "device": states.device}
        return cls(
            mean=s_bar.to(**out),
            V=V.to(**out),
            W=W.to(**out),
            eigenvalues=eigenvalues.to(**out),
            total_variance=total_variance.to(**out),
        )

    @property
    def rho(self) -> int:
        """Latent dimension."""
        return self.V.shape[1]

    @property
    def n_states(self) -> int:
        """Number n of learned states the space was fitted to."""
        return self.W.shape[0]

    @property
    def state_dim(self) -> int:
        """Dimension N of the initial states."""
        return self.V.shape[0]

    @property
    def explained_variance_ratio(self) -> torch.Tensor:
        """(rho,) fraction of the learned states' total variance along each latent axis.

        Non-increasing, non-negative, summing to at most 1 (exactly 1 when rho >= n - 1).
        """
        if self.total_variance <= 0:
            return torch.zeros_like(self.eigenvalues)
        return self.eigenvalues / self.total_variance

    @property
    def coordinate_std(self) -> torch.Tensor:
        """(rho,) standard deviation of the learned coordinates ``W`` along each latent axis.

        Equal to ``sqrt(eigenvalues)`` (the columns of ``W`` are uncorrelated, with sample
        variance the eigenvalue). A natural per-axis scale for the CMA-ES step size.
        """
        return self.eigenvalues.clamp_min(0).sqrt()

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        """Project initial states onto the latent space (eq. 20).

        Args:
            s: (..., N) initial states.

        Returns:
            (..., rho) latent coordinates ``w = V^T (s - s_bar)``.
        """
        if s.shape[-1] != self.state_dim:
            raise ValueError(
                f"states must have last dimension N={self.state_dim}, got shape {tuple(s.shape)}"
            )
        return (s - self.mean) @ self.V  # eq. (20)

    def decode(self, w: torch.Tensor) -> torch.Tensor:
        """Reconstruct full initial states from latent coordinates (eqs. 24, 31).

        Args:
            w: (..., rho) latent coordinates.

        Returns:
            (..., N) initial states ``s = V w + s_bar``, in ``w``'s dtype when it is floating
            point.
        """
        if w.shape[-1] != self.rho:
            raise ValueError(
                f"latent coordinates must have last dimension rho={self.rho}, "
                f"got shape {tuple(w.shape)}"
            )
        V = self.V.to(dtype=w.dtype, device=w.device)
        mean = self.mean.to(dtype=w.dtype, device=w.device)
        return w @ V.T + mean  # eqs. (24), (31)

    def reconstruction_error(self, states: torch.Tensor) -> torch.Tensor:
        """Euclidean distance between states and their latent reconstructions.

        Args:
            states: (batch, N) initial states.

        Returns:
            (batch,) ``||s - decode(encode(s))||``, in the states' units.
        """
        _check_states(states, "states")
        return (states - self.decode(self.encode(states))).norm(dim=-1)

    def to(self, *args, **kwargs) -> LatentSpace:
        """Copy with every tensor moved/cast by ``torch.Tensor.to(*args, **kwargs)``."""
        return LatentSpace(
            mean=self.mean.to(*args, **kwargs),
            V=self.V.to(*args, **kwargs),
            W=self.W.to(*args, **kwargs),
            eigenvalues=self.eigenvalues.to(*args, **kwargs),
            total_variance=self.total_variance.to(*args, **kwargs),
        )
