"""Slicing the printed parts with PrusaSlicer's command line (``prusa-slicer``, Debian package ``prusa-slicer``).

The check a fab shop makes: every part's 3MF, as written (print pose, build-plate placement, no re-arranging),
slices without errors on the printer's bed, and auto-generated support adds less than :data:`MAX_SUPPORT_FRACTION`
filament. The profile is PrusaSlicer's built-in FFF default (0.4 mm nozzle) with the Generic PETG values of the
bundled PrusaResearch profile (``data/prusaslicer-petg.ini``) and the printer's layer height, bed and height::

    >>> result = slice_part(Path("out/ring_px0.3mf"), PrinterConfig().settings())
    >>> result.filament_g, result.support_fraction          # doctest: +SKIP
    (22.2, 0.003)
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fixators.errors import FixatorError
from fixators.profiles import PrinterSettings

SLICER = "prusa-slicer"
PROFILE = Path(__file__).with_name("data") / "prusaslicer-petg.ini"
MAX_SUPPORT_FRACTION = 0.03
"""Auto-support may add at most this fraction of a part's filament (issue 12): a part that needs more is not
support-free in its print pose."""
SLICE_TIMEOUT_S = 300.0
"""Longest a single slice may take (a 220 mm panel slices in about 5 s on the development machine)."""

_FILAMENT_G = re.compile(r"^; (?:total )?filament used \[g\] = ([0-9.]+)", re.M)
_FILAMENT_MM = re.compile(r"^; filament used \[mm\] = ([0-9.]+)", re.M)
_TIME = re.compile(r"^; estimated printing time \(normal mode\) = (.+)$", re.M)


@dataclass(frozen=True)
class SliceResult:
    """One part sliced without and with auto support."""

    part: str
    filament_g: float
    filament_mm: float
    print_time_s: float
    support_filament_g: float

    @property
    def support_fraction(self) -> float:
        """Extra filament auto-support adds, as a fraction of the part's own."""
        return self.support_filament_g / self.filament_g if self.filament_g > 0 else 0.0

    @property
    def print_time_h(self) -> float:
        return self.print_time_s / 3600.0


def slicer_path() -> str | None:
    """The ``prusa-slicer`` executable, or None if it is not installed.

        >>> slicer_path()          # doctest: +SKIP
        '/usr/bin/prusa-slicer'
    """
    return shutil.which(SLICER)


def _seconds(text: str) -> float:
    total = 0.0
    for value, unit in re.findall(r"(\d+)([dhms])", text):
        total += int(value) * {"d": 86400, "h": 3600, "m": 60, "s": 1}[unit]
    return total


def _run(path: Path, printer: PrinterSettings, support: bool, out: Path) -> tuple[float, float, float]:
    exe = slicer_path()
    if exe is None:
        raise FixatorError("fixator.slice_parts: prusa-slicer is not installed (Debian: apt-get install prusa-slicer)")
    x, y, z = printer.build_volume_mm
    command = [exe, "--load", str(PROFILE), "--layer-height", f"{printer.layer_height_mm:g}",
               "--first-layer-height", f"{printer.layer_height_mm:g}", "--bed-shape", f"0x0,{x:g}x0,{x:g}x{y:g},0x{y:g}",
               "--max-print-height", f"{z:g}", "--support-material" if support else "--no-support-material",
               "--support-material-threshold", f"{90.0 - printer.max_overhang_deg:g}", "--dont-arrange",
               "--export-gcode", str(path), "--output", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=SLICE_TIMEOUT_S, check=False)
    if done.returncode != 0 or not out.is_file():
        lines = [line for line in (done.stderr + done.stdout).splitlines() if "error" in line.lower()] or \
            (done.stderr + done.stdout).splitlines()[-3:]
        raise FixatorError(f"fixator: PrusaSlicer cannot slice {path.name}: {' '.join(lines)[:400]}")
    gcode = out.read_text(errors="replace")
    grams, length, when = _FILAMENT_G.search(gcode), _FILAMENT_MM.search(gcode), _TIME.search(gcode)
    if not (grams and length and when):
        raise FixatorError(f"fixator: PrusaSlicer wrote no filament or time estimate for {path.name}")
    return float(grams.group(1)), float(length.group(1)), _seconds(when.group(1))


def slice_part(path: Path, printer: PrinterSettings) -> SliceResult:
    """Slice one part file (3MF or STL) as placed, without and with auto support; FixatorError on any failure.

        >>> slice_part(Path("out/panel_px.3mf"), PrinterConfig().settings()).print_time_h   # doctest: +SKIP
        2.0
    """
    with tempfile.TemporaryDirectory(prefix="liquifab-slice-") as tmp:
        grams, length, seconds = _run(path, printer, False, Path(tmp) / "plain.gcode")
        with_support, _, _ = _run(path, printer, True, Path(tmp) / "support.gcode")
    return SliceResult(part=path.stem, filament_g=grams, filament_mm=length, print_time_s=seconds,
                       support_filament_g=round(max(with_support - grams, 0.0), 3))


def slice_fixator(fixator, printer: PrinterSettings):
    """``fixator`` with every printed part sliced (its 3MF as written) and the print time and filament of each in
    its BOM row (``print_time_h``, ``filament_g``, support in the notes); a part whose auto-support adds more than
    :data:`MAX_SUPPORT_FRACTION` is a problem in ``checks``.

        >>> fixator = slice_fixator(build_fixator(spec, solution), PrinterConfig().settings())   # doctest: +SKIP
    """
    import dataclasses

    from fixators.export import write_3mf

    results: dict[str, SliceResult] = {}
    with tempfile.TemporaryDirectory(prefix="liquifab-parts-") as tmp:
        for part in fixator.printed_parts:
            path = Path(tmp) / f"{part.name}.3mf"
            write_3mf(part, path, printer)
            results[part.name] = slice_part(path, printer)
    rows = []
    for row in fixator.bom:
        r = results.get(row.part) if row.kind == "printed" else None
        if r is not None:
            row = dataclasses.replace(row, print_time_h=round(r.print_time_h, 3), filament_g=round(r.filament_g, 2),
                                      notes=f"{row.notes}; PrusaSlicer: {r.filament_g:.1f} g, {r.print_time_h:.2f} h, "
                                            f"auto-support +{r.support_fraction:.1%}")
        rows.append(row)
    problems = [f"{name}: auto-support adds {r.support_fraction:.1%} filament (> {MAX_SUPPORT_FRACTION:.0%}): not "
                f"support-free in its print pose" for name, r in results.items() if r.support_fraction > MAX_SUPPORT_FRACTION]
    checks = dataclasses.replace(fixator.checks, problems=fixator.checks.problems + tuple(problems))
    settings = dict(fixator.settings)
    settings["slicer"] = {name: {"filament_g": r.filament_g, "filament_mm": r.filament_mm, "print_time_s": r.print_time_s,
                                 "support_filament_g": r.support_filament_g, "support_fraction": round(r.support_fraction, 4)}
                          for name, r in results.items()}
    return dataclasses.replace(fixator, bom=tuple(rows), checks=checks, settings=settings)
