"""The self-contained ``report.html``: pictures embedded as data URIs, inline CSS, no network access.

A small inline script checks that every picture decoded (``naturalWidth > 0``) and sets the document title to
``ok <n>`` (or ``error: ...``); the browser test reads it back with ``chromium --headless --dump-dom``.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Check", "Picture", "report_html"]


@dataclass(frozen=True)
class Check:
    """One verdict of the report: ``verdict`` is ``pass``, ``fail``, ``not checked`` or ``info``."""

    subject: str
    check: str
    verdict: str
    detail: str = ""


@dataclass(frozen=True)
class Picture:
    caption: str
    path: Path
    """The PNG on disk (embedded; the caption links to the file by ``href``)."""
    href: str


_CSS = """
body { font-family: -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif; margin: 0; color: #1d2330;
       background: #f6f7f9; }
header { background: #1f4e99; color: white; padding: 18px 28px; }
header h1 { margin: 0 0 4px 0; font-size: 22px; }
header p { margin: 0; opacity: 0.85; }
main { padding: 8px 28px 40px 28px; max-width: 1280px; }
section { background: white; border-radius: 8px; padding: 12px 20px; margin: 16px 0;
          box-shadow: 0 1px 3px rgba(0,0,0,0.08); }
h2 { font-size: 18px; margin: 6px 0 12px 0; }
table { border-collapse: collapse; font-size: 14px; margin-bottom: 8px; }
th, td { text-align: left; padding: 4px 10px; border-bottom: 1px solid #e3e6ea; vertical-align: top; }
th { background: #eef1f5; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.pass { color: #176d2c; font-weight: 600; } .fail { color: #b3261e; font-weight: 600; }
.not-checked, .skipped { color: #8a6d00; font-weight: 600; } .info { color: #555; }
figure { margin: 10px 0 22px 0; } figure img { max-width: 100%; border: 1px solid #e3e6ea; border-radius: 4px; }
figcaption { font-size: 13px; color: #444; margin-top: 4px; }
ul.files { columns: 2; font-size: 14px; } code { font-size: 13px; }
"""

_SCRIPT = """
(function () {
  var errors = [];
  window.addEventListener('error', function (e) { errors.push(String(e.message || 'error')); }, true);
  function check() {
    var images = Array.prototype.slice.call(document.images);
    var bad = images.filter(function (img) { return !img.complete || img.naturalWidth === 0; });
    var result = errors.length ? 'error: ' + errors.join('; ')
               : bad.length ? 'error: ' + bad.length + ' picture(s) did not load' : 'ok ' + images.length;
    document.title = result;
    var status = document.getElementById('render-status');
    if (status) { status.textContent = result; }
  }
  if (document.readyState === 'complete') { check(); } else { window.addEventListener('load', check); }
})();
"""


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _number(value: object) -> str:
    if isinstance(value, bool) or value is None:
        return "—" if value is None else ("yes" if value else "no")
    if isinstance(value, int):
        return f"{value:d}"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.6g}"
    return str(value)


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _verdict_class(verdict: str) -> str:
    return verdict.replace(" ", "-")


def report_html(*, title: str, subtitle: str, stages: Sequence[tuple[str, str, str, Mapping[str, object]]],
                checks: Sequence[Check], pictures: Sequence[Picture], files: Sequence[str],
                glb: tuple[str, Path] | None = None, numbers: Sequence[tuple[str, Mapping[str, object]]] = (),
                viewer: str | None = None) -> str:
    """The page. ``stages``: ``(name, status, message, summary numbers)``; ``numbers``: extra tables
    ``(heading, {key: value})``; ``files``: every file of the output folder (relative links);
    ``glb``: ``(relative href, path)`` of the liquid body (linked and embedded for download); ``viewer``: the
    interactive 3D view section (:func:`liquifab.report.viewer.viewer_section`), shown after the verdict."""
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f"<title>{_esc(title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
           f"<header><h1>{_esc(title)}</h1><p>{_esc(subtitle)}</p></header>", "<main>"]
    passed = sum(1 for c in checks if c.verdict == "pass")
    failed = [c for c in checks if c.verdict == "fail"]
    verdict = "fail" if failed else "pass"
    out += ['<section id="verdict">', "<h2>Verdict</h2>",
            f'<p class="{verdict}">{"FAILED" if failed else "ALL CHECKS PASSED"}: {passed} passed, {len(failed)} failed, '
            f'{sum(1 for c in checks if c.verdict == "not checked")} not checked.</p>',
            '<p class="info">page check: <span id="render-status">script did not run</span></p>', "</section>"]
    if viewer:
        out.append(viewer)
    out += ['<section id="checks">', "<h2>Checks</h2>",
            "<table><tr><th>subject</th><th>check</th><th>verdict</th><th>detail</th></tr>"]
    for c in checks:
        out.append(f"<tr><td>{_esc(c.subject)}</td><td>{_esc(c.check)}</td>"
                   f'<td class="{_verdict_class(c.verdict)}">{_esc(c.verdict)}</td><td>{_esc(c.detail)}</td></tr>')
    out += ["</table>", "</section>"]
    if pictures:
        out += ['<section id="pictures">', "<h2>Pictures</h2>"]
        for picture in pictures:
            out.append(f'<figure><img alt="{_esc(picture.caption)}" src="{_data_uri(picture.path, "image/png")}">'
                       f'<figcaption>{_esc(picture.caption)} (<a href="{_esc(picture.href)}">{_esc(picture.href)}</a>)'
                       "</figcaption></figure>")
        out.append("</section>")
    out += ['<section id="stages">', "<h2>Stages and key numbers</h2>"]
    for name, status, message, summary in stages:
        css = "pass" if status == "ok" else _verdict_class(status) if status in ("skipped", "not checked") else "fail"
        out.append(f'<h3>{_esc(name)} — <span class="{css}">{_esc(status)}</span></h3>')
        if message:
            out.append(f"<p>{_esc(message)}</p>")
        if summary:
            out.append("<table>")
            out += [f'<tr><th>{_esc(k)}</th><td class="num">{_esc(_number(v))}</td></tr>' for k, v in summary.items()]
            out.append("</table>")
    for heading, table in numbers:
        out.append(f"<h3>{_esc(heading)}</h3><table>")
        out += [f'<tr><th>{_esc(k)}</th><td class="num">{_esc(_number(v))}</td></tr>' for k, v in table.items()]
        out.append("</table>")
    out.append("</section>")
    if glb is not None:
        href, path = glb
        out += ['<section id="model">', "<h2>3D model</h2>",
                f'<p>The liquid body as binary glTF for any 3D viewer (outer, inner and wetted surfaces as named meshes, '
                f'free surfaces coloured by wall thickness): <a href="{_esc(href)}">{_esc(href)}</a> '
                f'({Path(path).stat().st_size / 1e6:.2f} MB), or the copy embedded in this page: '
                f'<a download="{_esc(Path(href).name)}" href="{_data_uri(path, "model/gltf-binary")}">download</a>.</p>',
                "</section>"]
    out += ['<section id="files">', f"<h2>Files ({len(files)})</h2>", '<ul class="files">']
    out += [f'<li><a href="{_esc(f)}"><code>{_esc(f)}</code></a></li>' for f in files]
    out += ["</ul>", "</section>", "</main>", f"<script>{_SCRIPT}</script>", "</body>", "</html>", ""]
    return "\n".join(out)
