"""CAHVORE: CAHVOR with a moving entrance pupil and a general (fish-eye to perspective) lens.

The model of Gennery (extended with Xiong): the ray at angle theta from O enters through the
pupil point C + s(theta)*O, s(theta) = (theta/sin(theta) - 1)*(e0 + e1*theta^2 + e2*theta^4),
and is mapped to the distorted radius chi of a lens of linearity L (1 perspective, 0 fish-eye,
P for the general type 3):

    chi = tan(L*theta)/L (L > 0),  sin(L*theta)/L (L < 0),  theta (L = 0)        # (1)

3D->2D (cmod_cahvore_3d_to_2d_general): with p = P - C, zeta = p.O, lambda = p - zeta*O,
theta solves g(theta) = zeta*sin(theta) - lambda*cos(theta) - (theta - sin(theta))*E(theta)
= 0 by Newton's method from atan2(lambda, zeta)                                   # (2)
then rp = (lambda/chi)*O + (1 + r0 + r1*chi^2 + r2*chi^4)*lambda_vec and
x = rp.H/rp.A, y = rp.V/rp.A, range = rp.A.                                       # (3)

2D->3D (cmod_cahvore_2d_to_3d_general): rp = ((V - yA) x (H - xA)) / (A.(V x H)),
chi' = |rp - (rp.O)O| / rp.O, Newton solves (1 + r0)*chi + r1*chi^3 + r2*chi^5 = chi',
theta inverts (1), and the ray is C + s(theta)*O, sin(theta)*unit(lambda') + cos(theta)*O.

Both Newton loops follow cmod's per-point rule: each pass re-evaluates the terms at the
current value, then stops if the previous step was below 1e-8; at most 100 passes.

References
----------
D. B. Gennery, "Generalized camera calibration including fish-eye lenses", International
Journal of Computer Vision 68 (2006) 239-266.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from kvres_core.camera._base import (
    EPSILON,
    IDENTITY,
    FloatArray,
    ModelBase,
    cross,
    dot,
    matvec,
    norm,
    outer,
    ray_basis,
    scaled,
    vecmat,
)
from kvres_core.camera.cahvor import NEWTON_TOL

__all__ = ["CAHVORE", "CAHVORE_MAX_ITER", "MTYPES", "cahvore_linearity"]

CAHVORE_MAX_ITER = 100
"""cmod's iteration limit (MAX_NEWTON in cmod_cahvore.c)."""

MTYPES = {1: "perspective", 2: "fish-eye", 3: "general"}
"""CAHVORE model types and cmod's names for them."""

_SMALL = 1e-8  # cmod's on-axis threshold for theta (3D->2D) and chi' (2D->3D)


def cahvore_linearity(mtype: int, mparm: float) -> float:
    """The lens linearity L: 1 for type 1, 0 for type 2, ``mparm`` for type 3."""
    if mtype == 1:
        return 1.0
    if mtype == 2:
        return 0.0
    if mtype == 3:
        return float(mparm)
    raise ValueError(f"mtype must be 1, 2 or 3 (perspective, fish-eye, general), got {mtype!r}")


def _chi_of_theta(linearity: float, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """chi(theta) of eq. (1) and psi = d chi / d theta as cmod writes it."""
    linth = linearity * theta
    if linearity < -EPSILON:
        return np.sin(linth) / linearity, np.cos(linth)
    if linearity > EPSILON:
        return np.tan(linth) / linearity, (1 / np.cos(linth)) ** 2
    return theta, np.ones_like(theta)


def _newton_theta(
    zeta: FloatArray, lam: FloatArray, e: FloatArray, tol: float, max_iter: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Newton's method on g(theta) of eq. (2): theta, its cosine and sine, and upsilon =
    g'(theta), each as at the point's last iteration."""
    theta = np.arctan2(lam, zeta)
    dtheta = np.ones_like(theta)
    costh = np.zeros_like(theta)
    sinth = np.zeros_like(theta)
    upsilon = np.zeros_like(theta)
    active = np.ones(theta.shape, dtype=bool)
    for _ in range(max_iter):
        ct, st = np.cos(theta), np.sin(theta)
        th2 = theta * theta
        th3 = theta * th2
        th4 = theta * th3
        ups = (
            zeta * ct
            + lam * st
            - (1 - ct) * (e[0] + e[1] * th2 + e[2] * th4)
            - (theta - st) * (2 * e[1] * theta + 4 * e[2] * th3)
        )
        costh = np.where(active, ct, costh)
        sinth = np.where(active, st, sinth)
        upsilon = np.where(active, ups, upsilon)
        active &= ~(np.abs(dtheta) < tol)
        if not active.any():
            break
        g = zeta * st - lam * ct - (theta - st) * (e[0] + e[1] * th2 + e[2] * th4)
        moving = active & (np.abs(ups) > EPSILON)
        dtheta = np.where(active, np.where(moving, g / np.where(moving, ups, 1.0), 0.0), dtheta)
        theta = np.where(moving, theta - dtheta, theta)
    return theta, costh, sinth, upsilon


def _newton_chi(
    chip: FloatArray, r: FloatArray, tol: float, max_iter: int
) -> tuple[FloatArray, FloatArray]:
    """Newton's method on (1 + r0) chi + r1 chi^3 + r2 chi^5 = chi': chi and chi^3 (as at the
    point's last iteration)."""
    chi = chip.copy()
    dchi = np.ones_like(chi)
    chi3 = np.zeros_like(chi)
    active = np.ones(chi.shape, dtype=bool)
    for _ in range(max_iter):
        c2 = chi * chi
        c3 = chi * c2
        c4 = chi * c3
        c5 = chi * c4
        chi3 = np.where(active, c3, chi3)
        active &= ~(np.abs(dchi) < tol)
        if not active.any():
            break
        deriv = (1 + r[0]) + 3 * r[1] * c2 + 5 * r[2] * c4
        step = ((1 + r[0]) * chi + r[1] * c3 + r[2] * c5 - chip) / deriv
        dchi = np.where(active, step, dchi)
        chi = np.where(active, chi - dchi, chi)
    return chi, chi3


def cahvore_project(
    model: CAHVORE,
    points: FloatArray,
    *,
    jacobian: bool = False,
    tol: float = NEWTON_TOL,
    max_iter: int = CAHVORE_MAX_ITER,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """cmod_cahvore_3d_to_2d over arrays: uv (N, 2), range (N,), d uv / d points (N, 2, 3)."""
    o, r, e, lin = model.o, model.r, model.e, model.linearity
    p_c = points - model.c
    zeta = dot(p_c, o)
    lam3 = p_c - scaled(zeta, o)
    lam = norm(lam3)

    # Newton's method on g(theta) of eq. (2); upsilon is g'(theta)
    theta, costh, sinth, upsilon = _newton_theta(zeta, lam, e, tol, max_iter)

    out_of_bounds = ~(theta * abs(lin) < math.pi / 2 - EPSILON)
    small = theta < _SMALL
    chi, psi = _chi_of_theta(lin, theta)
    chi2 = chi * chi
    chi3 = chi * chi2
    chi4 = chi * chi3
    zetap = lam / chi
    mu = r[0] + r[1] * chi2 + r[2] * chi4
    rp = scaled(zetap, o) + scaled(1 + mu, lam3)
    rp = np.where(small[..., None], p_c, rp)  # eq. (3) on the axis: rp = p

    alpha = dot(rp, model.a)
    xh = dot(rp, model.h) / alpha
    yh = dot(rp, model.v) / alpha
    uv = np.stack([xh, yh], axis=-1)
    # cmod returns without an answer here ("theta out of bounds"); NaN says so
    uv[out_of_bounds] = np.nan
    alpha = np.where(out_of_bounds, np.nan, alpha)
    if not jacobian:
        return uv, alpha, None

    nu = 2 * r[1] * chi + 4 * r[2] * chi3
    m33 = (1 + mu)[..., None, None] * IDENTITY
    u3 = scaled(zetap * psi * sinth / (chi * upsilon) - (1 + mu), o)
    m33 = m33 + outer(u3, np.broadcast_to(o, u3.shape))
    u3 = scaled(nu * psi * sinth / upsilon, lam3)
    m33 = m33 - outer(u3, np.broadcast_to(o, u3.shape))
    u3 = scaled(1 / (chi * lam) - psi * costh / (chi2 * upsilon), o)
    m33 = m33 + outer(u3, lam3)
    u3 = scaled(nu * psi * costh / (lam * upsilon), lam3)
    drpdp = m33 + outer(u3, lam3)
    drpdp_axis = (1 + r[0]) * IDENTITY - r[0] * outer(o, o)
    drpdp = np.where(small[..., None, None], drpdp_axis, drpdp)

    dxhdrp = scaled(1 / alpha, model.h - scaled(xh, model.a))
    dyhdrp = scaled(1 / alpha, model.v - scaled(yh, model.a))
    par = np.stack([vecmat(dxhdrp, drpdp), vecmat(dyhdrp, drpdp)], axis=-2)
    return uv, alpha, par


def cahvore_ray(
    model: CAHVORE,
    uv: FloatArray,
    *,
    jacobian: bool = False,
    tol: float = NEWTON_TOL,
    max_iter: int = CAHVORE_MAX_ITER,
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    """cmod_cahvore_2d_to_3d over arrays: origin, direction (N, 3) and their partials (N, 3, 2)."""
    o, r, e, lin = model.o, model.r, model.e, model.linearity
    _, _, w3 = ray_basis(model, uv)
    avh1 = 1 / float(dot(model.a, cross(model.v, model.h)))
    rp = avh1 * w3
    zetap = dot(rp, o)
    lambdap3 = rp - scaled(zetap, o)
    lambdap = norm(lambdap3)
    chip = lambdap / zetap

    # Newton's method on (1 + r0) chi + r1 chi^3 + r2 chi^5 = chi'
    chi, chi3 = _newton_chi(chip, r, tol, max_iter)

    # theta from chi, inverting eq. (1)
    linchi = lin * chi
    if lin < -EPSILON:
        theta = np.arcsin(linchi) / lin
    elif lin > EPSILON:
        theta = np.arctan(linchi) / lin
    else:
        theta = chi
    theta2 = theta * theta
    theta3 = theta * theta2
    theta4 = theta * theta3
    sinth = np.sin(theta)
    costh = np.cos(theta)
    epoly = e[0] + e[1] * theta2 + e[2] * theta4
    s = (theta / sinth - 1) * epoly
    small = chip < _SMALL
    origin = model.c + scaled(s, o)
    direction = scaled(sinth, lambdap3 / lambdap[..., None]) + scaled(costh, o)
    origin = np.where(small[..., None], model.c, origin)
    direction = np.where(small[..., None], o, direction)
    if not jacobian:
        return origin, direction, None, None

    drpdx = -avh1 * cross(model.v, model.a)
    drpdy = avh1 * cross(model.h, model.a)
    nu = 2 * r[1] * chi + 4 * r[2] * chi3
    omega = nu * chi + chip / chi
    t = (1 / sinth - theta * costh / (sinth * sinth)) * epoly + (theta / sinth - 1) * (
        2 * e[1] * theta + 4 * e[2] * theta3
    )
    _, psi = _chi_of_theta(lin, theta)
    oo = outer(o, o)
    o_l = outer(np.broadcast_to(o, lambdap3.shape), lambdap3)
    l_o = outer(lambdap3, np.broadcast_to(o, lambdap3.shape))
    l_l = outer(lambdap3, lambdap3)

    def k(x: FloatArray) -> FloatArray:
        return x[..., None, None]

    dcpdrp = o_l * k(t / (psi * zetap * lambdap * omega)) - oo * k(t * chip / (psi * zetap * omega))
    n33 = k(sinth / lambdap) * IDENTITY
    n33 = n33 + oo * k(lambdap * sinth / (psi * zetap * zetap * omega) - sinth / lambdap)
    n33 = n33 - l_o * k(costh / (psi * zetap * zetap * omega))
    n33 = n33 - o_l * k(sinth / (psi * zetap * lambdap * omega))
    drdrp = n33 + l_l * k(
        costh / (psi * zetap * lambdap * lambdap * omega) - sinth / (lambdap * lambdap * lambdap)
    )
    # on the axis: no pupil motion, and the direction turns as (I - O O^T) rp / (|rp| (1 + r0))
    on_axis = small[..., None, None]
    dcpdrp = np.where(on_axis, 0.0, dcpdrp)
    drdrp_axis = (IDENTITY - oo) / k(norm(rp) * (1 + r[0]))
    drdrp = np.where(on_axis, drdrp_axis, drdrp)

    ppar = np.stack([matvec(dcpdrp, drpdx), matvec(dcpdrp, drpdy)], axis=-1)
    upar = np.stack([matvec(drdrp, drpdx), matvec(drdrp, drpdy)], axis=-1)
    return origin, direction, ppar, upar


@dataclass(frozen=True, eq=False, repr=False, init=False)
class CAHVORE(ModelBase):
    """CAHVOR plus a moving entrance pupil and a choice of lens: C, A, H, V, O, R, E, T, P.

    Parameters
    ----------
    c, a, h, v, o, r : (3,) array_like
        As for :class:`~kvres_core.camera.CAHVOR`; here R applies to chi, the distorted
        radius of eq. (1).
    e : (3,) array_like
        Entrance-pupil terms e0, e1, e2, metres: the pupil slides along O by s(theta).
    mtype : int
        Model type T: 1 perspective, 2 fish-eye, 3 general (PDS MODEL_COMPONENT_8).
    mparm : float
        Linearity P of the general type (MODEL_COMPONENT_9); ignored for types 1 and 2.
    xdim, ydim : int, keyword-only
        Image size in pixels, -1 when unknown.

    Notes
    -----
    ``project`` returns range = rp.A of cmod's internal distorted vector: not a distance
    (it grows without bound towards 90 degrees off axis). ``unproject`` returns the ray from
    the entrance pupil C + s*O; on the O axis (chi' < 1e-8) it returns C and O itself.
    """

    o: FloatArray
    r: FloatArray
    e: FloatArray
    mtype: int
    mparm: float = 0.0

    vector_fields: ClassVar[tuple[str, ...]] = ("c", "a", "h", "v", "o", "r", "e")
    scalar_fields: ClassVar[tuple[str, ...]] = ("mtype", "mparm", "xdim", "ydim")

    def __init__(
        self,
        c: npt.ArrayLike,
        a: npt.ArrayLike,
        h: npt.ArrayLike,
        v: npt.ArrayLike,
        o: npt.ArrayLike,
        r: npt.ArrayLike,
        e: npt.ArrayLike,
        mtype: int | float,
        mparm: float = 0.0,
        *,
        xdim: int = -1,
        ydim: int = -1,
    ) -> None:
        self._assign(
            c=c, a=a, h=h, v=v, o=o, r=r, e=e, mtype=mtype, mparm=mparm, xdim=xdim, ydim=ydim
        )

    def _check_model(self) -> None:
        mtype: object = self.mtype
        if isinstance(mtype, float) and mtype.is_integer():
            mtype = int(mtype)  # PDS labels write the type as 3.0
        if isinstance(mtype, bool) or not isinstance(mtype, int | np.integer):
            raise ValueError(f"mtype must be 1, 2 or 3, got {self.mtype!r}")
        cahvore_linearity(int(mtype), 0.0)  # raises ValueError for an unknown type
        object.__setattr__(self, "mtype", int(mtype))
        try:
            mparm = float(self.mparm)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"mparm must be a number, got {self.mparm!r}") from exc
        if not math.isfinite(mparm):
            raise ValueError(f"mparm must be finite, got {self.mparm!r}")
        object.__setattr__(self, "mparm", mparm)

    @property
    def linearity(self) -> float:
        """L: 1 (type 1), 0 (type 2) or P (type 3)."""
        return cahvore_linearity(self.mtype, self.mparm)

    def _project(
        self, points: FloatArray, jacobian: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        return cahvore_project(self, points, jacobian=jacobian)

    def _unproject(
        self, uv: FloatArray, jacobian: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
        return cahvore_ray(self, uv, jacobian=jacobian)
