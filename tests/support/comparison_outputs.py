"""Reading what a comparison writes (the PDF's text, the metrics' schema) and a tiny comparison's settings."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, env=env)


# ------------------------------------------------------------------------------ reading the PDF
def pdf_strings(chunk: bytes) -> str:
    """The text of the ``(...)`` strings of one BT..ET block, PDF escapes undone."""
    out = []
    for m in re.finditer(rb"\(((?:\\.|[^\\)])*)\)", chunk):
        s = re.sub(rb"\\([()\\])", rb"\1", m.group(1))
        out.append(s.decode("latin-1"))
    return "".join(out)


def pdf_pages(path: Path) -> list[list[str]]:
    """Per page (in the page tree's order), the text objects in drawing order."""
    from pypdf import PdfReader

    pages = []
    for page in PdfReader(path).pages:
        raw = page.get_contents().get_data()  # the content stream, decoded
        pages.append([pdf_strings(b) for b in re.findall(rb"BT(.*?)ET", raw, re.S)])
    return pages


# ------------------------------------------------------------------------------ the metrics' schema
#: one episode's metrics as ``workbench simulate`` writes them: keys and nesting (the spec of metrics.json)
CORE_SCHEMA = {
    "reference": None, "scenario": {"q2_0": None, "duration_s": None, "mode": None, "limits": None, "ref_min": None,
                                    "ref_max": None, "rate_limit": None, "accel_limit": None, "seed": None,
                                    "platform_force_N": None, "platform_torque_Nm": None},
    "status": None, "reason": None, "peak_q2_rad": None, "q2_at_end_rad": None, "energy_gain_J": None,
    "task1": {"y_e_max_mm": None, "y_e_rms_mm": None, "orientation_max_mrad": None, "orientation_rms_mrad": None,
              "yaw_max_mrad": None, "yaw_rms_mrad": None},
    "thrust": {"Fx_rms_N": None, "Fx_peak_N": None, "Fy_rms_N": None, "Fy_peak_N": None, "tau_z_rms_Nm": None,
               "tau_z_peak_Nm": None, "impulse_Ns": None},
    "limits": {"torque_peak_ratio": None, "speed_peak_ratio": None, "saturated_fraction": None,
               "wrench_saturated_fraction": None, "any_saturated_fraction": None},
    "wall_s": None, "real_time_factor": None, "controller": None, "reference_stats": None,
}


#: ... and as a comparison writes them (metrics.json of ``workbench compare``)
COMPARED_SCHEMA = CORE_SCHEMA | {"time_to_reach": {"amplitude_rad": None, "t_s": None}, "optimality_gap": None,
                                 "reference_spec": None, "trace": None}


#: the header of metrics.csv, in order
CSV_COLUMNS = [
    "reference", "scenario.q2_0", "scenario.duration_s", "scenario.mode", "scenario.limits", "scenario.ref_min",
    "scenario.ref_max", "scenario.rate_limit", "scenario.accel_limit", "scenario.seed", "scenario.platform_force_N",
    "scenario.platform_torque_Nm", "status", "reason",
    "peak_q2_rad", "q2_at_end_rad", "energy_gain_J", "task1.y_e_max_mm", "task1.y_e_rms_mm",
    "task1.orientation_max_mrad", "task1.orientation_rms_mrad", "task1.yaw_max_mrad", "task1.yaw_rms_mrad",
    "thrust.Fx_rms_N", "thrust.Fx_peak_N", "thrust.Fy_rms_N", "thrust.Fy_peak_N", "thrust.tau_z_rms_Nm",
    "thrust.tau_z_peak_Nm", "thrust.impulse_Ns", "limits.torque_peak_ratio", "limits.speed_peak_ratio",
    "limits.saturated_fraction", "limits.wrench_saturated_fraction", "limits.any_saturated_fraction", "wall_s",
    "real_time_factor", "controller", "time_to_reach.amplitude_rad", "time_to_reach.t_s",
    "optimality_gap", "reference_spec", "trace",
]


def schema(obj: dict) -> dict:
    """The keys of ``obj`` and of its nested objects, in order (values dropped)."""
    return {k: schema(v) if isinstance(v, dict) else None for k, v in obj.items()}


def tiny_config(**kw):
    from workbench.compare import CompareConfig
    from workbench.scenario import Scenario

    options = {"render": False} | kw
    return CompareConfig(references=("hold",), q2_0=(0.1,), base=Scenario(duration_s=0.2), jobs=1,
                         progress=False, analysis=False, **options)
