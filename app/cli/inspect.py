"""``kvres inspect``: what KVRes reads from real PDS3 products and labels, and PDS4 labels.

For each PDS3 label (or product with an attached label) it prints the camera model, the arm's
joint angles, and the tool position of the shipped arm model (rigid, and with gravity sag)
against the one the flight software wrote into the label. For each Mars 2020 PDS4 label
(``.xml``) it prints the camera model and its frame, both readings of the arm's joint angles,
the temperatures, the attitude, the sol and the local times. It is the first thing to run on
real data.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from kvres_core.arm.kinematics import fiducial_in_rover, mer_arm
from kvres_core.camera import CAHVORE, CameraModel
from kvres_core.errors import KVResError
from kvres_core.io.articulation import ArmState, read_articulation
from kvres_core.io.camera_label import from_pds_label
from kvres_core.io.pds import load_label, read_image
from kvres_core.io.pds4 import read_pds4_image, read_pds4_label

__all__ = ["ToolCheck", "cmd_inspect", "inspect_products", "label_files", "tool_check"]

_SUFFIXES = {".lbl", ".img", ".xml"}
_ROVER_NAMES = {"mera": "Spirit", "merb": "Opportunity", "msl": "Curiosity"}


@dataclass(frozen=True)
class ToolCheck:
    """The arm model's tool origin against the flight software's, for one label."""

    tool: str
    label_origin_m: np.ndarray
    rigid_m: np.ndarray
    sagged_m: np.ndarray

    @property
    def rigid_error_mm(self) -> float:
        return float(np.linalg.norm(self.rigid_m - self.label_origin_m) * 1e3)

    @property
    def sagged_error_mm(self) -> float:
        return float(np.linalg.norm(self.sagged_m - self.label_origin_m) * 1e3)


def label_files(paths: Iterable[str | Path]) -> list[Path]:
    """The label and product files named, folders expanded (sorted, ``.LBL``, ``.IMG``,
    ``.xml``)."""
    found: list[Path] = []
    for entry in map(Path, paths):
        if entry.is_dir():
            found.extend(sorted(p for p in entry.iterdir() if p.suffix.lower() in _SUFFIXES))
        else:
            found.append(entry)
    return found


def tool_check(state: ArmState) -> ToolCheck | None:
    """FK of the shipped MER arm at the label's encoder angles, or None when not possible."""
    if state.rover not in ("mera", "merb") or state.tool is None or state.tool_origin_m is None:
        return None
    arm = mer_arm(state.rover, tool=state.tool)
    q = np.asarray(state.joint_angles_rad[: arm.n_joints], dtype=np.float64)
    origin = np.zeros(3)
    normal = np.array([0.0, 0.0, 1.0])
    rigid, _ = fiducial_in_rover(arm, q, origin, normal, deflection=False)
    sagged, _ = fiducial_in_rover(arm, q, origin, normal, attitude_rad=state.attitude_rad)
    return ToolCheck(
        tool=state.tool,
        label_origin_m=np.asarray(state.tool_origin_m, dtype=np.float64),
        rigid_m=rigid,
        sagged_m=sagged,
    )


def _vec(v: Sequence[float] | np.ndarray, fmt: str = "{:+.6f}") -> str:
    return "(" + ", ".join(fmt.format(float(x)) for x in v) + ")"


def _model_lines(model: CameraModel) -> list[str]:
    kind = type(model).__name__
    if isinstance(model, CAHVORE):
        kind += f" T={model.mtype} P={model.mparm:g}"
    internal = model.internal()
    size = f"{model.xdim}x{model.ydim}" if model.xdim > 0 else "size unknown"
    return [
        f"  camera    {kind}, {size}, hs {internal.hs:.2f} px, centre "
        f"({internal.hc:.1f}, {internal.vc:.1f}) px",
        f"            C = {_vec(model.c)} m   A = {_vec(model.a)}",
    ]


def _hms(hours: float) -> str:
    seconds = round(hours * 3600.0)
    return f"{seconds // 3600:02d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def _describe_pds4(path: Path, out: TextIO) -> None:
    label = read_pds4_label(path)
    when = f"sol {label.sol}" if label.sol is not None else "sol ?"
    if label.lmst_h is not None:
        when += f", LMST {_hms(label.lmst_h)}"
    if label.ltst_h is not None:
        when += f", LTST {_hms(label.ltst_h)}"
    out.write(f"{label.product_id}  {label.host} (PDS4)  {label.instrument_id}  {when}\n")
    if label.camera_model is None:
        out.write("  camera    none: the label has no geom:Camera_Model_Parameters\n")
    else:
        for line in _model_lines(label.camera_model):
            out.write(line + "\n")
        interp = label.model_interpolation
        at = "" if interp is None else f", interpolated at {interp[0].lower()} {interp[1]:g}"
        out.write(f"            frame {label.model_frame}{at}\n")
    image = Path(label.source).with_name(label.image_file or "")
    if label.image_file and image.is_file():
        pixels = read_pds4_image(path)
        out.write(
            f"  image     {pixels.shape[1]}x{pixels.shape[0]} {pixels.dtype}, DN "
            f"{int(pixels.min())}..{int(pixels.max())}, mean {float(pixels.mean()):.1f}\n"
        )
    elif label.image_file:
        out.write(f"  image     {label.image_file} (not beside the label)\n")
    for kind, angles in (
        ("hall sensor", label.hall_angles_rad),
        ("resolver", label.resolver_angles_rad),
    ):
        chosen = " (used)" if kind.startswith(label.sensor) else ""
        text = " ".join(f"{a:+.5f}" for a in angles) or "none"
        out.write(f"  joints    {kind} (rad){chosen}: {text}\n")
    joints = ", ".join(f"{n.split()[0].lower()} {t:+.1f}" for n, t in label.joint_temperatures_c)
    camera_t = label.camera_temperature_c
    out.write(
        f"  temp      camera {'?' if camera_t is None else f'{camera_t:+.2f}'} °C "
        f"(temperature_c); joints °C: {joints or 'none'}\n"
    )
    if label.attitude_rad is not None and label.gravity_unit is not None:
        roll, pitch = label.attitude_rad
        out.write(
            f"  attitude  gravity {_vec(label.gravity_unit, '{:+.4f}')}: roll "
            f"{np.degrees(roll):+.2f}°, pitch {np.degrees(pitch):+.2f}°\n"
        )
    out.write(
        f"  tool      {label.selected_instrument}: no shipped arm model for Mars 2020 "
        "(kvres ingest FOLDER --arm arm.json)\n"
    )


def _describe(path: Path, out: TextIO) -> ToolCheck | None:
    if path.suffix.lower() == ".xml":
        _describe_pds4(path, out)
        return None
    label = load_label(path)
    state = read_articulation(label)
    rover = _ROVER_NAMES.get(state.rover or "", "unknown rover")
    when = f"sol {state.sol}" if state.sol is not None else "sol ?"
    if state.ltst_h is not None:
        when += f", LTST {_hms(state.ltst_h)}"
    out.write(f"{state.product_id or path.name}  {state.host_id} ({rover})  ")
    out.write(f"{state.instrument_id}  {when}\n")
    try:
        for line in _model_lines(from_pds_label(label)):
            out.write(line + "\n")
    except KVResError as exc:
        out.write(f"  camera    none: {exc}\n")
    if path.suffix.lower() == ".img" and "IMAGE" in label:
        pixels = read_image(path)
        out.write(
            f"  image     {pixels.shape[1]}x{pixels.shape[0]} {pixels.dtype}, DN "
            f"{int(pixels.min())}..{int(pixels.max())}, mean {float(pixels.mean()):.1f}\n"
        )
    angles = " ".join(f"{a:+.5f}" for a in state.joint_angles_rad)
    out.write(f"  joints    encoders (rad): {angles}\n")
    check = tool_check(state)
    if check is None:
        out.write(f"  tool      {state.tool_frame}: no shipped arm model for this rover/tool\n")
        return None
    rigid_d = (check.rigid_m - check.label_origin_m) * 1e3
    sag_d = (check.sagged_m - check.label_origin_m) * 1e3
    out.write(f"  tool      {state.tool_frame}, flight software: {_vec(check.label_origin_m)} m\n")
    out.write(
        f"            rigid FK:      {_vec(check.rigid_m)} m, off by {_vec(rigid_d, '{:+.1f}')} mm"
        f" = {check.rigid_error_mm:.1f} mm\n"
    )
    out.write(
        f"            FK with sag:   {_vec(check.sagged_m)} m, off by {_vec(sag_d, '{:+.1f}')} mm"
        f" = {check.sagged_error_mm:.1f} mm\n"
    )
    return check


def inspect_products(paths: Sequence[str], *, out: TextIO) -> int:
    """Print each product's camera model, joint angles and the arm model's tool position.

    Returns the exit status: 0 when every file was read, 1 when any failed (each failure is
    reported and the others go on).
    """
    files = label_files(paths)
    if not files:
        out.write("kvres inspect: no .LBL, .IMG or .xml files found\n")
        return 1
    checks: list[ToolCheck] = []
    failed = 0
    for path in files:
        try:
            check = _describe(path, out)
        except KVResError as exc:
            out.write(f"{path.name}: {exc}\n")
            failed += 1
        else:
            if check is not None:
                checks.append(check)
        out.write("\n")
    if checks:
        rigid = np.array([c.rigid_error_mm for c in checks])
        sag = np.array([c.sagged_error_mm for c in checks])
        out.write(
            f"Arm model vs flight software over {len(checks)} labels: rigid FK RMS "
            f"{np.sqrt(np.mean(rigid**2)):.1f} mm (max {rigid.max():.1f}), with gravity sag RMS "
            f"{np.sqrt(np.mean(sag**2)):.1f} mm (max {sag.max():.1f})\n"
        )
    if failed:
        out.write(f"{failed} of {len(files)} files could not be read\n")
    return 1 if failed else 0


def cmd_inspect(args: argparse.Namespace) -> int:
    """``kvres inspect PATHS...``."""
    return inspect_products(args.paths, out=sys.stdout)
