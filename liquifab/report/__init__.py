"""Pictures and reports: wall-thickness maps, sections, convergence and sweep plots (``render``), the liquid
body as ``.glb`` (``glb``), the self-contained ``report.html`` (``html``), volume / radius sweeps (``sweep``)
and the comparison of a 3D scan with the solved model (``compare``). See ``liquifab/report/README.md``.

Light on import: nothing here loads matplotlib until a picture is drawn.
"""
