"""A learned prior over the 21 digit angles: a Gaussian mixture, as a Mahalanobis penalty.

Monocular body and hand fitting leans on a pose prior where the image says little: SMPLify
(Bogo et al. 2016, "Keep it SMPL") adds a mixture of Gaussians fitted to motion-capture poses
and approximates its negative log-likelihood by its best component, and MANO (Romero et al.
2017, "Embodied Hands") models the hand's pose space by a PCA of scanned poses. Here the
mixture is over the digit angles in degrees (DOF columns 0..20; the wrist is folded into the
root by the fit):

``penalty(a) = min_k [ (a - mu_k)^T P_k (a - mu_k) + c_k ] - min_k c_k``

with ``P_k`` the component's precision and ``c_k = log det S_k - 2 log pi_k`` (twice the
negative log-likelihood of the best component, up to a constant), so it is zero at the mean of
the most probable component, never negative, and a Mahalanobis distance squared near a
component. The fit weighs it in its own cost's units (:meth:`PosePrior.terms`): a departure of
one standard deviation costs as much as one keypoint missed by ``weight_mm``.

The shipped prior (``data/hand_pose_prior.json``, schema ``vhand.pose-prior/1``) is made by
``scripts/fit_pose_prior.py`` from the built-in gestures and animations, none of the closed
loop's test gestures nor their handshapes; its ``source`` says how. :func:`fit_pose_prior`
fits one (expectation-maximisation with a variance floor: a few dozen handshapes cannot
estimate a 21 x 21 covariance alone).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vhand_live.errors import ConfigError
from vhand_live.model.kinematics import NUM_DIGIT_ANGLES

FloatArray = NDArray[np.float64]

SCHEMA: Final = "vhand.pose-prior/1"
DEFAULT_PATH: Final = Path(__file__).parent / "data" / "hand_pose_prior.json"


class PriorTerms(NamedTuple):
    """The prior as the LM kernel takes it, already weighted: the kernel adds
    ``min_k [d_k^T precisions[k] d_k + offsets[k]]`` (``d_k = a - means[k]``) to its cost,
    which is zero for no component (``K = 0``: no prior)."""

    means: FloatArray  # (K, 21) degrees
    precisions: FloatArray  # (K, 21, 21) weight x precision, cost per deg^2
    offsets: FloatArray  # (K,) weight x (c_k - min c), cost


NO_PRIOR_TERMS: Final = PriorTerms(
    np.zeros((0, NUM_DIGIT_ANGLES)),
    np.zeros((0, NUM_DIGIT_ANGLES, NUM_DIGIT_ANGLES)),
    np.zeros(0),
)


@dataclass(frozen=True, eq=False)
class PosePrior:
    """A Gaussian mixture over the 21 digit angles (degrees).

    Attributes
    ----------
    means_deg : (K, 21) component means.
    covariances : (K, 21, 21) component covariances, deg^2 (symmetric positive definite).
    mixture_weights : (K,) component probabilities (sum 1).
    source : how the prior was made (data, exclusions, settings; written with it).
    """

    means_deg: FloatArray
    covariances: FloatArray
    mixture_weights: FloatArray
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        means = np.asarray(self.means_deg, dtype=np.float64)
        cov = np.asarray(self.covariances, dtype=np.float64)
        mix = np.asarray(self.mixture_weights, dtype=np.float64)
        n = NUM_DIGIT_ANGLES
        if means.ndim != 2 or means.shape[1] != n or means.shape[0] < 1:
            raise ConfigError(f"pose prior: means_deg must be (K, {n}), got {means.shape}")
        k = means.shape[0]
        if cov.shape != (k, n, n):
            raise ConfigError(f"pose prior: covariances must be ({k}, {n}, {n}), got {cov.shape}")
        if mix.shape != (k,) or np.any(mix <= 0) or not np.isclose(mix.sum(), 1.0):
            raise ConfigError("pose prior: mixture_weights must be K positive numbers summing to 1")
        if not (np.all(np.isfinite(means)) and np.all(np.isfinite(cov))):
            raise ConfigError("pose prior: means and covariances must be finite")
        if not np.allclose(cov, np.swapaxes(cov, 1, 2)) or np.any(np.linalg.eigvalsh(cov) <= 0):
            raise ConfigError("pose prior: every covariance must be symmetric positive definite")
        object.__setattr__(self, "means_deg", means)
        object.__setattr__(self, "covariances", cov)
        object.__setattr__(self, "mixture_weights", mix)

    @property
    def components(self) -> int:
        return int(self.means_deg.shape[0])

    @property
    def precisions(self) -> FloatArray:
        """(K, 21, 21) inverse covariances, 1/deg^2."""
        return self._derived[0]

    @property
    def offsets(self) -> FloatArray:
        """(K,) ``c_k - min c``: what each component adds beyond its Mahalanobis term."""
        return self._derived[1]

    @cached_property
    def _derived(self) -> tuple[FloatArray, FloatArray]:
        precisions = np.asarray(np.linalg.inv(self.covariances), dtype=np.float64)
        precisions = 0.5 * (precisions + np.swapaxes(precisions, 1, 2))
        c = np.linalg.slogdet(self.covariances)[1] - 2.0 * np.log(self.mixture_weights)
        return precisions, np.asarray(c - c.min(), dtype=np.float64)

    # ------------------------------------------------------------------ the penalty
    def component_values(self, angles_deg: ArrayLike) -> FloatArray:
        """(..., K) each component's ``d^T P d + c_k - min c`` at angles (..., 21) degrees."""
        a = np.asarray(angles_deg, dtype=np.float64)[..., None, :NUM_DIGIT_ANGLES]
        d = a - self.means_deg
        maha = np.einsum("...ki,kij,...kj->...k", d, self.precisions, d)
        return np.asarray(maha + self.offsets, dtype=np.float64)

    def penalty(self, angles_deg: ArrayLike) -> FloatArray:
        """(...) the penalty at angles (..., 21) or (..., 24) degrees (the first 21 are used)."""
        return np.asarray(self.component_values(angles_deg).min(axis=-1), dtype=np.float64)

    def gradient(self, angles_deg: ArrayLike) -> FloatArray:
        """(..., 21) d penalty / d angle (per degree): ``2 P_k d`` of the best component."""
        a = np.asarray(angles_deg, dtype=np.float64)[..., :NUM_DIGIT_ANGLES]
        best = np.argmin(self.component_values(a), axis=-1)
        d = a - self.means_deg[best]
        return np.asarray(
            2.0 * np.einsum("...ij,...j->...i", self.precisions[best], d), dtype=np.float64
        )

    def terms(self, weight_mm: float) -> PriorTerms:
        """The kernel's weighted terms: one standard deviation costs as much as a keypoint
        missed by ``weight_mm`` (the fit's cost is in m^2); 0 gives no prior."""
        if not weight_mm >= 0 or not np.isfinite(weight_mm):
            raise ConfigError(f"pose prior weight must be >= 0 mm, got {weight_mm!r}")
        if weight_mm == 0:
            return NO_PRIOR_TERMS
        w = (weight_mm / 1000.0) ** 2
        return PriorTerms(
            np.ascontiguousarray(self.means_deg),
            np.ascontiguousarray(w * self.precisions),
            np.ascontiguousarray(w * self.offsets),
        )

    # ------------------------------------------------------------------ files
    def to_json(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "dofs": "digit angles, DOF columns 0..20 (vhand_live.model.dofs), degrees",
            "means_deg": np.round(self.means_deg, 6).tolist(),
            "covariances_deg2": np.round(self.covariances, 6).tolist(),
            "mixture_weights": np.round(self.mixture_weights, 9).tolist(),
            "source": self.source,
        }

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def from_json(cls, data: Any, where: str = "pose prior") -> PosePrior:
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            raise ConfigError(f"{where}: not a {SCHEMA} file")
        try:
            mix = np.asarray(data["mixture_weights"], dtype=np.float64)
            return cls(
                np.asarray(data["means_deg"], dtype=np.float64),
                np.asarray(data["covariances_deg2"], dtype=np.float64),
                mix / mix.sum(),
                dict(data.get("source", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @classmethod
    def load(cls, path: Path) -> PosePrior:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read the pose prior {path}: {exc}") from None
        return cls.from_json(data, str(path))


@lru_cache(maxsize=1)
def shipped_pose_prior() -> PosePrior:
    """The prior shipped with the package (``data/hand_pose_prior.json``)."""
    return PosePrior.load(DEFAULT_PATH)


def fit_pose_prior(
    samples_deg: ArrayLike,
    components: int = 1,
    *,
    floor_deg: float = 3.0,
    seed: int = 0,
    iterations: int = 200,
    source: dict[str, Any] | None = None,
) -> PosePrior:
    """A Gaussian mixture fitted to (N, 21) digit angles by expectation-maximisation.

    Each covariance gets ``floor_deg^2`` on its diagonal after every M step (the variance of
    a DOF the samples barely move, and what a few dozen samples cannot tell). Deterministic for
    a ``seed``: k-means++ picks the initial means.
    """
    x = np.asarray(samples_deg, dtype=np.float64)[:, :NUM_DIGIT_ANGLES]
    n, dim = x.shape
    if components < 1 or n < components:
        raise ConfigError(f"pose prior: need at least {components} samples, got {n}")
    floor = np.eye(dim) * float(floor_deg) ** 2
    rng = np.random.default_rng(seed)
    means = [x[rng.integers(n)]]
    for _ in range(components - 1):
        d2 = np.min([np.sum((x - m) ** 2, axis=1) for m in means], axis=0)
        means.append(x[rng.choice(n, p=d2 / d2.sum())])
    mu = np.array(means)
    # a few k-means (Lloyd) steps, then each cluster's own covariance: the usual start of EM
    # (from the samples' overall covariance it can settle with one component over two clusters)
    for _ in range(20):
        label = np.argmin(((x[:, None, :] - mu[None]) ** 2).sum(axis=2), axis=1)
        mu = np.array(
            [x[label == k].mean(axis=0) if np.any(label == k) else mu[k] for k in range(components)]
        )
    cov = np.empty((components, dim, dim))
    mix = np.empty(components)
    for k in range(components):
        members = x[label == k]
        d = members - mu[k]
        cov[k] = (d.T @ d / max(len(members), 1)) + floor
        mix[k] = max(len(members), 1) / n
    mix /= mix.sum()
    previous = -np.inf
    for _ in range(iterations):
        # E step: responsibilities from each component's log density
        log_p = np.empty((n, components))
        for k in range(components):
            d = x - mu[k]
            chol = np.linalg.cholesky(cov[k])
            z = np.linalg.solve(chol, d.T)
            log_p[:, k] = np.log(mix[k]) - np.log(np.diag(chol)).sum() - 0.5 * np.sum(z * z, axis=0)
        top = log_p.max(axis=1, keepdims=True)
        log_norm = top[:, 0] + np.log(np.exp(log_p - top).sum(axis=1))
        resp = np.exp(log_p - log_norm[:, None])
        # M step
        total = resp.sum(axis=0) + 1e-12
        mix = total / n
        mu = (resp.T @ x) / total[:, None]
        for k in range(components):
            d = x - mu[k]
            cov[k] = (resp[:, k, None] * d).T @ d / total[k] + floor
        likelihood = float(log_norm.mean())
        if likelihood - previous < 1e-9:
            break
        previous = likelihood
    return PosePrior(mu, 0.5 * (cov + np.swapaxes(cov, 1, 2)), mix / mix.sum(), source or {})
