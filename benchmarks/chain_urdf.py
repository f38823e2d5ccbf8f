"""Write a random serial-chain URDF (revolute and prismatic joints) for benchmarks."""

from __future__ import annotations

import numpy as np


def random_chain_urdf(n: int, seed: int = 0, prismatic_every: int = 4) -> str:
    """URDF text of an n-joint chain with random axes, offsets, masses and full inertias."""
    rng = np.random.default_rng(seed)
    parts = [f'<robot name="chain{n}">', '<link name="base"/>']
    parent = "base"
    for i in range(1, n + 1):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        kind = "prismatic" if prismatic_every and i % prismatic_every == 0 else "revolute"
        xyz = rng.normal(size=3) * 0.2
        rpy = rng.uniform(-np.pi, np.pi, 3)
        mass = rng.uniform(0.5, 2.0)
        dims = rng.uniform(0.05, 0.3, 3)
        ixx, iyy, izz = (mass / 12 * (dims[1] ** 2 + dims[2] ** 2), mass / 12 * (dims[0] ** 2 + dims[2] ** 2),
                         mass / 12 * (dims[0] ** 2 + dims[1] ** 2))
        com = rng.normal(size=3) * 0.1
        crpy = rng.uniform(-np.pi, np.pi, 3)
        limit = '<limit lower="-1" upper="1" effort="100" velocity="10"/>'
        parts.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'
            f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>{limit}</joint>'
        )
        parts.append(
            f'<link name="l{i}"><inertial><origin xyz="{com[0]} {com[1]} {com[2]}" rpy="{crpy[0]} {crpy[1]} {crpy[2]}"/>'
            f'<mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        )
        parent = f"l{i}"
    parts.append("</robot>")
    return "\n".join(parts)
