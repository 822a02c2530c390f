"""Bounds derived from the link model, for conditions the laws check when they are built.

The contraction condition (33) of paper 003 needs an upper bound of ||dg/dq||, the Hessian of
the gravity potential, over all configurations. It is estimated here by sampling
``computeGeneralizedGravityDerivatives`` over the joint range (plus the neutral configuration):
a sampled maximum is a lower estimate of the supremum, so callers multiply it by a safety factor
(see :mod:`hvsa_control.laws.fj_impedance`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import weakref

import numpy as np
import pinocchio

from hvsa_control.model.links import LinkModel

FloatArray = np.ndarray


@dataclass(frozen=True)
class GravityHessianBound:
    """Sampled maximum of the spectral norm of dg/dq.

    Attributes:
        value: max over the samples of ||dg/dq||_2, N m / rad.
        samples: number of configurations sampled.
        worst: the sampled configuration where it was reached, rad.
    """

    value: float
    samples: int
    worst: FloatArray = field(repr=False)


def gravity_hessian_bound(links: LinkModel, samples: int = 2048, seed: int = 0,
                          data: pinocchio.Data | None = None) -> GravityHessianBound:
    """Estimate max_q ||dg/dq||_2 by sampling the joint range uniformly.

    Args:
        links: the link model.
        samples: random configurations (the neutral one is added).
        seed: seed of the sampler (the same seed gives the same estimate).
        data: scratch data (a fresh one if None).

    The result is kept per link model and (samples, seed): later calls return the same
    (immutable) result at once.
    """
    known = _BOUNDS.setdefault(links, {})
    if (samples, seed) not in known:
        known[(samples, seed)] = _sampled_bound(links, samples, seed, data)
    return known[(samples, seed)]


#: Bounds already sampled, per link model (immutable) and (samples, seed): a gain change of a
#: law that checks (33) must not sample the robot again on the control thread.
_BOUNDS: weakref.WeakKeyDictionary[LinkModel, dict[tuple[int, int], GravityHessianBound]] = (
    weakref.WeakKeyDictionary())


def _sampled_bound(links: LinkModel, samples: int, seed: int,
                   data: pinocchio.Data | None) -> GravityHessianBound:
    data = data if data is not None else links.create_data()
    lower, upper = links.sample_range()
    rng = np.random.default_rng(seed)
    configurations = np.vstack((np.zeros((1, links.n)) + np.clip(0.0, lower, upper),
                                rng.uniform(lower, upper, size=(samples, links.n))))
    best, worst = 0.0, configurations[0]
    for q in configurations:
        value = float(np.linalg.norm(links.gravity_jacobian(data, q), 2))
        if value > best:
            best, worst = value, q
    worst = np.array(worst)
    worst.setflags(write=False)  # shared by every caller (see gravity_hessian_bound)
    return GravityHessianBound(best, int(configurations.shape[0]), worst)
