"""Robots the flexible-joint tests run over: shipped ones and random chains of many sizes."""

from __future__ import annotations

import numpy as np

from hvsa_control.model import flexible_joint_robot, FlexibleJointRobot, load_robot
from hvsa_control.model.links import links_from_urdf, random_chain
from hvsa_control.model.robot import shipped_urdf_dirs

#: Sizes of the random chains.
CHAIN_SIZES = (2, 3, 4, 5, 6)
#: Every robot of the model tests (the tendon joint included).
MODEL_ROBOTS = ('antagonistic_joint', 'lwr_joint2', 'panda_fj') + tuple(
    f'chain{n}' for n in CHAIN_SIZES)
#: Robots with linear elastic joints (the laws of paper 003): the antagonistic link with a
#: linear spring instead of its tendons, the shipped ones, and the chains.
LAW_ROBOTS = ('antagonistic_link', 'lwr_joint2', 'panda_fj') + tuple(
    f'chain{n}' for n in CHAIN_SIZES)


def chain_robot(n: int, seed: int | None = None) -> FlexibleJointRobot:
    """A random chain with LWR-class joints: K 3000-20000 N m/rad, B 0.2-1 kg m^2.

    Joint 2 of the 3-joint chain has no spring damping (D = 0), to exercise that path.
    """
    seed = n if seed is None else seed
    links = random_chain(n, seed=seed)
    rng = np.random.default_rng(100 + seed)
    k = rng.uniform(3000.0, 20000.0, n)
    d = k * rng.uniform(2e-4, 6e-4, n)
    if n == 3:
        d[1] = 0.0
    b = rng.uniform(0.2, 1.0, n)
    return flexible_joint_robot(links, k, d, b, name=f'chain{n}')


def antagonistic_link() -> FlexibleJointRobot:
    """The 1 kg m^2 link of paper 000 with a linear elastic joint of 003's kind."""
    path = next(d / 'antagonistic_joint.urdf' for d in shipped_urdf_dirs()
                if (d / 'antagonistic_joint.urdf').is_file())
    return flexible_joint_robot(links_from_urdf(path), 1000.0, 0.5, 0.5,
                                name='antagonistic_link')


def make_robot(name: str) -> FlexibleJointRobot:
    if name.startswith('chain'):
        return chain_robot(int(name[len('chain'):]))
    if name == 'antagonistic_link':
        return antagonistic_link()
    return load_robot(name)


def random_state(robot: FlexibleJointRobot, rng: np.random.Generator,
                 deflection: float = 1e-3) -> tuple[np.ndarray, ...]:
    """(q, qd, theta, theta_d) inside the joint range, springs deflected by ~deflection."""
    lower, upper = robot.links.sample_range()
    q = rng.uniform(lower, upper)
    qd = rng.normal(size=robot.n)
    if robot.m == robot.n:
        theta = q + deflection * rng.normal(size=robot.m)
    else:
        theta = robot.transmission.coupling.T @ q + 0.1 * rng.normal(size=robot.m)  # type: ignore
    theta_d = rng.normal(size=robot.m)
    return q, qd, theta, theta_d
