"""An interactive 3D view inside report.html: no library, no network — a canvas, a few hundred lines of script.

Meshes travel as base64 arrays in a JSON block; the script projects them, sorts the triangles back to front and
fills them with a light from the viewer (a 2D canvas painter: runs in any browser, GPU or not). Drag to turn,
wheel to zoom; a checkbox per group (the liquid body, each fixator part, the habitat); for a habitat a step slider
shows it growing. After the first frame the script writes what it drew into ``#viewer-status`` (triangles and
painted pixels, or the error), which the headless-Chromium test reads.

    >>> layer = mesh_layer("liquid", "liquid body", V, F, thickness_colours(t))
    >>> html = viewer_section([layer], steps=1)
"""

from __future__ import annotations

import base64
import json

import numpy as np

VIEWER_TRIANGLES_PER_BODY = 4000
"""Triangles per liquid body in the page: the canvas painter sorts and fills every triangle each frame, and
4000 per body keeps a 10-brick habitat under a quarter second per frame while the walls still read."""

THICKNESS_COLOURMAP = "viridis"
"""Wall thickness colours, as in thickness.png."""


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def mesh_layer(name: str, group: str, vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray | None = None,
               step: int = 0) -> dict:
    """One mesh of the view: float32 positions (mm), uint32 triangles, uint8 RGB per vertex (grey if None)."""
    vertices = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces, dtype=np.uint32)
    if colours is None:
        colours = np.full((len(vertices), 3), 170, dtype=np.uint8)
    return {"name": name, "group": group, "step": int(step), "positions": _b64(vertices), "triangles": _b64(faces),
            "colours": _b64(np.asarray(colours, dtype=np.uint8))}


def thickness_colours(thickness: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """Per-vertex RGB from wall thickness (NaN grey), on the shared range [lo, hi]."""
    import matplotlib

    t = np.asarray(thickness, float)
    finite = np.isfinite(t)
    lo = float(np.nanmin(t)) if lo is None and finite.any() else (lo or 0.0)
    hi = float(np.nanmax(t)) if hi is None and finite.any() else (hi or 1.0)
    scaled = np.clip((t - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    rgb = (np.asarray(matplotlib.colormaps[THICKNESS_COLOURMAP](np.where(finite, scaled, 0.0)))[:, :3] * 255).round()
    rgb[~finite] = 170
    return rgb.astype(np.uint8)


def viewer_section(layers: list[dict], steps: int, caption: str = "") -> str:
    """The ``<section id="viewer">`` of report.html with its data and script."""
    data = json.dumps({"layers": layers, "steps": int(steps)}, separators=(",", ":"))
    groups = list(dict.fromkeys(layer["group"] for layer in layers))
    boxes = "".join(f'<label><input type="checkbox" class="viewer-group" value="{g}" checked> {g}</label> '
                    for g in groups)
    slider = (f'<label>step <input type="range" id="viewer-step" min="1" max="{steps}" value="{steps}"> '
              f'<span id="viewer-step-value">{steps}</span> of {steps}</label>') if steps > 1 else ""
    return ('<section id="viewer"><h2>3D view</h2>'
            f"<p>{caption} Drag to turn, wheel to zoom.</p>"
            f'<p class="controls">{boxes}{slider}</p>'
            '<canvas id="viewer-canvas" width="900" height="640" style="border:1px solid #ccc;max-width:100%"></canvas>'
            '<p class="info">viewer: <span id="viewer-status">script did not run</span></p>'
            f'<script type="application/json" id="viewer-data">{data}</script>'
            f"<script>{_SCRIPT}</script></section>")


_SCRIPT = r"""
(function () {
  const status = document.getElementById("viewer-status");
  try {
    const data = JSON.parse(document.getElementById("viewer-data").textContent);
    const canvas = document.getElementById("viewer-canvas");
    const ctx = canvas.getContext("2d");
    const decode = (text, Type) => { const bin = atob(text); const bytes = new Uint8Array(bin.length);
      for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i); return new Type(bytes.buffer); };
    const layers = data.layers.map(l => ({ ...l, p: decode(l.positions, Float32Array),
      t: decode(l.triangles, Uint32Array), c: decode(l.colours, Uint8Array) }));
    let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (const l of layers) for (let i = 0; i < l.p.length; i += 3) for (let k = 0; k < 3; k++) {
      lo[k] = Math.min(lo[k], l.p[i + k]); hi[k] = Math.max(hi[k], l.p[i + k]); }
    const centre = [0, 1, 2].map(k => (lo[k] + hi[k]) / 2);
    const radius = Math.max(1e-6, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
    let yaw = 0.7, pitch = 0.45, zoom = 1.0, step = data.steps;
    const shown = new Set(layers.map(l => l.group));
    function draw() {
      const w = canvas.width, h = canvas.height, s = zoom * 0.45 * Math.min(w, h) / radius;
      const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
      const tris = [];
      for (const l of layers) {
        if (!shown.has(l.group) || (l.step && l.step > step)) continue;
        const n = l.p.length / 3, q = new Float32Array(n * 3);
        for (let i = 0; i < n; i++) {
          const x = l.p[3 * i] - centre[0], y = l.p[3 * i + 1] - centre[1], z = l.p[3 * i + 2] - centre[2];
          const x1 = cy * x - sy * y, y1 = sy * x + cy * y;           // turn about z (up)
          const y2 = cp * y1 - sp * z, z2 = sp * y1 + cp * z;         // tilt towards the viewer
          q[3 * i] = w / 2 + s * x1; q[3 * i + 1] = h / 2 - s * z2; q[3 * i + 2] = s * y2;
        }
        for (let f = 0; f < l.t.length; f += 3) {
          const a = l.t[f], b = l.t[f + 1], c = l.t[f + 2];
          const ux = q[3 * b] - q[3 * a], uy = q[3 * b + 1] - q[3 * a + 1], ud = q[3 * b + 2] - q[3 * a + 2];
          const vx = q[3 * c] - q[3 * a], vy = q[3 * c + 1] - q[3 * a + 1], vd = q[3 * c + 2] - q[3 * a + 2];
          const nd = ux * vy - uy * vx, nx = uy * vd - ud * vy, ny = ud * vx - ux * vd;
          const light = 0.35 + 0.65 * Math.abs(nd) / Math.max(1e-12, Math.hypot(nd, nx, ny));  // facing the viewer: bright
          const depth = q[3 * a + 2] + q[3 * b + 2] + q[3 * c + 2];
          tris.push([depth, l, q, a, b, c, light]);
        }
      }
      tris.sort((m, n) => n[0] - m[0]);
      ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, w, h);
      for (const [, l, q, a, b, c, light] of tris) {
        const col = k => Math.round((l.c[3 * a + k] + l.c[3 * b + k] + l.c[3 * c + k]) / 3 * light);
        ctx.fillStyle = `rgb(${col(0)},${col(1)},${col(2)})`; ctx.strokeStyle = ctx.fillStyle;
        ctx.beginPath(); ctx.moveTo(q[3 * a], q[3 * a + 1]); ctx.lineTo(q[3 * b], q[3 * b + 1]);
        ctx.lineTo(q[3 * c], q[3 * c + 1]); ctx.closePath(); ctx.fill(); ctx.stroke();
      }
      const pixels = ctx.getImageData(0, 0, w, h).data;
      let painted = 0;
      for (let i = 0; i < pixels.length; i += 16) if (pixels[i] < 250 || pixels[i + 1] < 250 || pixels[i + 2] < 250) painted++;
      status.textContent = `drew ${tris.length} triangles, ${painted * 4} painted pixels`;
    }
    let drag = null;
    canvas.addEventListener("mousedown", e => { drag = [e.clientX, e.clientY]; });
    window.addEventListener("mouseup", () => { drag = null; });
    window.addEventListener("mousemove", e => { if (!drag) return;
      yaw += (e.clientX - drag[0]) * 0.01; pitch += (e.clientY - drag[1]) * 0.01; drag = [e.clientX, e.clientY]; draw(); });
    canvas.addEventListener("wheel", e => { e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw(); },
                            { passive: false });
    for (const box of document.querySelectorAll(".viewer-group")) box.addEventListener("change", () => {
      if (box.checked) shown.add(box.value); else shown.delete(box.value); draw(); });
    const slider = document.getElementById("viewer-step");
    if (slider) slider.addEventListener("input", () => { step = Number(slider.value);
      document.getElementById("viewer-step-value").textContent = slider.value; draw(); });
    draw();
  } catch (error) {
    status.textContent = "error: " + error;
  }
})();
"""
