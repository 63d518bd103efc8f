"""The quaternion rigid-body stepper (Omelyan 1998, as used by Martys & Mountain 1999), NumPy.

Each body has centre X, velocity V, unit quaternion Q (body → lab), body-frame angular
velocity ω and principal moments I.  One step of length Δt under lab-frame force F and torque T:

* translation, velocity Verlet: X' = X + Δt V + Δt²/2 F/M,  V' = V + Δt/2 (F + F')/M;
* rotation: Q' = Q + Q̇ Δt + Δt²/2 (Q̈ − 2ΛQ), with Q̇ = ½ Q∘(0, ω), Q̈ = ½ (Q̇∘(0, ω) + Q∘(0, ω̇))
  and the multiplier from |Q'| = 1:
  Δt² Λ = 1 − s₁Δt²/2 − √(1 − s₁Δt² − s₂Δt³ − (s₃ − s₁²)Δt⁴/4),  s₁ = Q̇·Q̇, s₂ = Q̇·Q̈, s₃ = Q̈·Q̈;
* ω' = ω + Δt/2 (ω̇ + ω̇'), where ω̇' (Euler's equations, I_x ω̇_x = T_x + (I_y − I_z) ω_y ω_z
  and cyclic, in the body frame of Q') depends on ω' itself: it is iterated to a fixed point
  whose residual is reported (Martys & Mountain found three iterations enough for their
  accuracy; converging to 1e-12 takes 6–10).

This module is the rotation and translation maths; driving it with the DPD forces of a System
(the cross-check against the RATTLE route) builds on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["QuaternionBodies", "quaternion_multiply", "rotation_matrices"]


def quaternion_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products p∘q of (..., 4) arrays (w, x, y, z)."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """Body → lab rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def _pure(v: np.ndarray) -> np.ndarray:
    return np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)


@dataclass
class QuaternionBodies:
    """The state of B rigid bodies: mass (B,), moments (B, 3), position, velocity (B, 3),
    quaternion (B, 4), body-frame ω (B, 3)."""

    mass: np.ndarray
    moments: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    omega: np.ndarray
    tolerance: float = 1e-12
    max_iterations: int = 100

    def __post_init__(self) -> None:
        if np.any(np.asarray(self.moments) <= 0):
            raise ValueError("principal moments must be > 0 (a planar or collinear body?)")
        self.last_iterations = 0
        self.last_residual = 0.0

    def _omega_dot(self, omega: np.ndarray, torque_body: np.ndarray) -> np.ndarray:
        i1, i2, i3 = np.moveaxis(self.moments, -1, 0)
        w1, w2, w3 = np.moveaxis(omega, -1, 0)
        t1, t2, t3 = np.moveaxis(torque_body, -1, 0)
        return np.stack(
            [
                (t1 + (i2 - i3) * w2 * w3) / i1,
                (t2 + (i3 - i1) * w3 * w1) / i2,
                (t3 + (i1 - i2) * w1 * w2) / i3,
            ],
            axis=-1,
        )

    def _to_body(self, lab: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
        return np.einsum("bji,bj->bi", rotation_matrices(quaternion), lab)

    def drift(self, dt: float, force: np.ndarray, torque: np.ndarray) -> None:
        """First half of the step: new X and Q from the forces and torques (lab) at t; the
        half-kicked V and the ω̇(t) the second half needs are kept."""
        q, omega = self.quaternion, self.omega
        self._omega_dot_start = self._omega_dot(omega, self._to_body(torque, q))
        q_dot = 0.5 * quaternion_multiply(q, _pure(omega))
        q_ddot = 0.5 * (
            quaternion_multiply(q_dot, _pure(omega))
            + quaternion_multiply(q, _pure(self._omega_dot_start))
        )
        s1 = np.einsum("bk,bk->b", q_dot, q_dot)
        s2 = np.einsum("bk,bk->b", q_dot, q_ddot)
        s3 = np.einsum("bk,bk->b", q_ddot, q_ddot)
        root = 1 - s1 * dt**2 - s2 * dt**3 - (s3 - s1**2) * dt**4 / 4
        if np.any(root < 0):
            raise FloatingPointError(
                "the quaternion step has no unit solution: the rotation per step is too "
                "large; use a smaller dt"
            )
        lam_dt2 = 1 - s1 * dt**2 / 2 - np.sqrt(root)
        self.quaternion = q + q_dot * dt + dt**2 / 2 * q_ddot - lam_dt2[:, None] * q
        acceleration = force / self.mass[:, None]
        self.position = self.position + dt * self.velocity + dt**2 / 2 * acceleration
        self._velocity_half = self.velocity + dt / 2 * acceleration

    def kick(self, dt: float, force: np.ndarray, torque: np.ndarray) -> None:
        """Second half: V and ω at t + Δt from the forces and torques (lab) at t + Δt, with
        ω' found self-consistently (``last_iterations``, ``last_residual``)."""
        self.velocity = self._velocity_half + dt / 2 * force / self.mass[:, None]
        torque_body = self._to_body(torque, self.quaternion)
        start = self.omega + dt / 2 * self._omega_dot_start
        omega = self.omega.copy()
        iterations = 0
        while iterations < self.max_iterations:
            iterations += 1
            new = start + dt / 2 * self._omega_dot(omega, torque_body)
            residual = float(np.max(np.abs(new - omega)))
            omega = new
            if residual <= self.tolerance * max(1.0, float(np.max(np.abs(omega)))):
                break
        else:
            raise FloatingPointError(
                f"the angular-velocity iteration did not converge in {self.max_iterations} "
                f"iterations (residual {residual:.2e}); use a smaller dt"
            )
        self.omega = omega
        self.last_iterations = iterations
        self.last_residual = residual

    def angular_momentum(self) -> np.ndarray:
        """Lab-frame L = R (I ω) per body."""
        return np.einsum(
            "bij,bj->bi", rotation_matrices(self.quaternion), self.moments * self.omega
        )

    def kinetic_energy(self) -> np.ndarray:
        """Translational plus rotational kinetic energy per body."""
        return 0.5 * self.mass * np.einsum("bi,bi->b", self.velocity, self.velocity) + 0.5 * (
            np.einsum("bi,bi->b", self.moments, self.omega**2)
        )
