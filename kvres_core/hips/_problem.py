"""The weighted residuals of HIPS eq. (1) for one camera, and their Jacobian.

The Jacobian is analytic for the pose, chained from the model's point Jacobian (a camera
moved by dC sees P - dC; turned by d(phi) about C it sees P + (P - C) x d(phi)), and for the
intrinsics (they move only H and V, on which x and y depend linearly); forward differences of
the projection give the columns of O, R and E. Half-resolution detections are compared with
the full-resolution projection mapped by x_half = (x_full - 0.5) / 2.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.camera import CameraModel, CameraParametrisation
from kvres_core.transforms import skew

__all__ = ["Problem", "intrinsic_partials", "left_jacobian", "resolution_maps"]


_POSE = ("c_x", "c_y", "c_z", "rot_x", "rot_y", "rot_z")
_HALF_SCALE = {"full": (1.0, 0.0), "half": (0.5, -0.25)}  # x_half = 0.5 x_full - 0.25


def left_jacobian(rotvec: FloatArray) -> FloatArray:
    """SO(3) left Jacobian: exp(phi + d) = exp(J_l(phi) d) exp(phi) to first order."""
    theta = float(np.linalg.norm(rotvec))
    k = skew(rotvec)
    if theta < 1e-6:
        return np.asarray(np.eye(3) + 0.5 * k + (k @ k) / 6.0, dtype=np.float64)
    a = (1.0 - np.cos(theta)) / theta**2
    b = (theta - np.sin(theta)) / theta**3
    return np.asarray(np.eye(3) + a * k + b * (k @ k), dtype=np.float64)


class Problem:
    """The weighted residuals (1) of one camera and their Jacobian, with a one-point cache."""

    def __init__(
        self,
        par: CameraParametrisation,
        points: FloatArray,
        uv: FloatArray,
        scale: FloatArray,
        offset: FloatArray,
        sqrt_w: FloatArray,
        step: float,
    ) -> None:
        self.par = par
        self.points = points
        self.uv = uv
        self.scale = scale
        self.offset = offset
        self.sqrt_w = sqrt_w
        self.step = step
        self._key = b""
        self._cache: tuple[CameraModel, FloatArray, FloatArray | None] | None = None

    def _project(self, x: FloatArray, jacobian: bool) -> tuple[CameraModel, FloatArray, Any]:
        key = x.tobytes()
        if self._cache is not None and key == self._key:
            model, uv, jac = self._cache
            if jac is not None or not jacobian:
                return model, uv, jac
        model = self.par.to_model(x)
        if jacobian:
            uv, _, jac = model.project(self.points, jacobian=True)
        else:
            uv, _ = model.project(self.points)
            jac = None
        self._key, self._cache = key, (model, uv, jac)
        return model, uv, jac

    def _weigh(self, uv_full: FloatArray) -> FloatArray:
        predicted = self.scale[:, None] * uv_full + self.offset[:, None]
        return np.asarray(((predicted - self.uv) * self.sqrt_w[:, None]).ravel(), np.float64)

    def residuals(self, x: FloatArray) -> FloatArray:
        _, uv, _ = self._project(x, jacobian=False)
        return self._weigh(uv)

    def jacobian(self, x: FloatArray) -> FloatArray:
        model, uv, j_point = self._project(x, jacobian=True)
        n = self.points.shape[0]
        out = np.zeros((n, 2, self.par.size))
        full = self.par.full_vector(x)
        lever = skew(self.points - model.c)  # (n, 3, 3)
        j_rot = j_point @ lever @ left_jacobian(full[3:6])
        intrinsic = intrinsic_partials(model, uv, full)
        for i, name in enumerate(self.par.names):
            if name in _POSE:
                k = _POSE.index(name)
                out[:, :, i] = -j_point[:, :, k] if k < 3 else j_rot[:, :, k - 3]
            elif name in intrinsic:
                out[:, :, i] = intrinsic[name]
            else:
                out[:, :, i] = self._difference(x, i, uv)
        out *= (self.scale * self.sqrt_w)[:, None, None]
        return out.reshape(2 * n, self.par.size)

    def _difference(self, x: FloatArray, i: int, uv: FloatArray) -> FloatArray:
        """d uv / d x_i by a forward difference from ``uv`` = uv(x), (n, 2)."""
        h = self.step * max(1.0, abs(float(x[i])))
        up = x.copy()
        up[i] += h
        h = float(up[i] - x[i])  # the step actually taken
        return np.asarray((self.par.to_model(up).project(self.points)[0] - uv) / h, np.float64)


def intrinsic_partials(
    model: CameraModel, uv: FloatArray, full: FloatArray
) -> dict[str, FloatArray]:
    """d uv / d (hs, hc, vs, vc, theta), each (n, 2), without differencing.

    Every class ends its projection with x = (p.H) / (p.A), y = (p.V) / (p.A) of the
    (distorted) point p relative to C, and the intrinsics move only H and V. With
    d = p / (p.A), solved from [H; V; A] d = [x, y, 1], dx/dH = d and dy/dV = d; and
    H = |A| (hc a + hs h), V = |A| (vc a + vs (cos(theta) h - sin(theta) g)) in the unit
    frame (h, g = a x h, a) of the current model (``kvres_core.camera.params``).
    """
    a_norm = float(np.linalg.norm(model.a))
    a_hat = model.a / a_norm
    h_perp = model.h - float(model.h @ a_hat) * a_hat
    h_hat = h_perp / np.linalg.norm(h_perp)
    g_hat = np.cross(a_hat, h_hat)
    vs, theta = float(full[8]), float(full[10])
    v_hat = np.cos(theta) * h_hat - np.sin(theta) * g_hat
    dv_dtheta = vs * (-np.sin(theta) * h_hat - np.cos(theta) * g_hat)
    rhs = np.column_stack([uv, np.ones(uv.shape[0])])
    d = np.linalg.solve(np.stack([model.h, model.v, model.a]), rhs.T).T  # (n, 3)
    zero = np.zeros(uv.shape[0])
    along_a = a_norm * (d @ a_hat)
    return {
        "hs": np.column_stack([a_norm * (d @ h_hat), zero]),
        "hc": np.column_stack([along_a, zero]),
        "vs": np.column_stack([zero, a_norm * (d @ v_hat)]),
        "vc": np.column_stack([zero, along_a]),
        "theta": np.column_stack([zero, a_norm * (d @ dv_dtheta)]),
    }


def resolution_maps(resolution: npt.ArrayLike | None, n: int) -> tuple[FloatArray, FloatArray]:
    if resolution is None:
        return np.ones(n), np.zeros(n)
    res = np.broadcast_to(np.asarray(resolution, dtype=np.str_), (n,))
    bad = ~np.isin(res, list(_HALF_SCALE))
    if np.any(bad):
        raise ValueError(f"resolution must be 'full' or 'half', got {str(res[bad][0])!r}")
    scale = np.where(res == "half", 0.5, 1.0)
    return scale, np.where(res == "half", -0.25, 0.0)
