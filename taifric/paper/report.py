"""REPORT.md: one row per claim of the paper (claim, paper's number, ours with its spread,
verdict, one-line reason), the mode and the wall time."""
from __future__ import annotations

import datetime
import platform

VERDICT_MARK = {"reproduces": "✅ reproduces", "partly": "🟡 partly", "does not": "❌ does not"}


def _cell(s):
    return str(s).replace("|", "\\|").replace("\n", " ")


def engine_commit():
    """The engine's git commit (env TAIFRIC_ENGINE_COMMIT, else git in the package folder)."""
    import os
    import subprocess
    c = os.environ.get("TAIFRIC_ENGINE_COMMIT")
    if c:
        return c
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "describe", "--always", "--dirty"], cwd=here, capture_output=True,
                              text=True, timeout=10).stdout.strip() or "unknown"
    except Exception:
        return "unknown"


def write(results, path, mode, wall, times=None, ensembles=None, wall_label="wall time"):
    import taifric
    from .. import runtime
    claims = [c for r in results for c in r.claims]
    n = len(claims)
    counts = {k: sum(c["verdict"] == k for c in claims) for k in VERDICT_MARK}
    lines = [
        "# taifric paper: reproduction report",
        "",
        f"Paper: H. Sakaguchi, *Kinetic friction by a small number of intervening inelastic particles "
        f"between rough surfaces* (model and experiment table: `docs/MODEL.md`).",
        "",
        f"- mode: **{mode}**" + (" (short runs: fewer points, replicas and shorter stages than the paper; "
                                 "numbers are indicative)" if mode == "quick" else " (the paper's lengths)"),
        f"- {wall_label}: **{wall:.0f} s** ({wall / 60:.1f} min) for {len(results)} figures"
        + (f", {ensembles} ensemble runs" if ensembles else ""),
        f"- taifric {taifric.__version__}, {runtime.settings().get('arch')} {runtime.settings().get('precision')}, "
        f"engine commit {engine_commit()}, python {platform.python_version()}, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
        f"- claims: {n}; reproduces {counts['reproduces']}, partly {counts['partly']}, "
        f"does not {counts['does not']}",
        "",
        "Verdicts follow the rule stated in each row (never tuned to the paper). \"ours\" gives the value with "
        "its uncertainty (fit standard error, spread over replicas or initial conditions, or grid resolution).",
        "",
    ]
    import os
    here = os.path.dirname(os.path.abspath(path))
    if os.path.exists(os.path.join(here, "full", "REPORT.md")):
        lines += ["Full-mode results (the paper's lengths; the figures that were run): "
                  "[full/REPORT.md](full/REPORT.md)", ""]
    if times:
        lines += ["| figure | wall time (s) |", "| --- | --- |"]
        lines += [f"| [{k}]({k}.png) | {v:.0f} |" for k, v in times.items()]
        lines.append("")
    lines += ["| fig | claim | paper | ours | verdict | reason | rule |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in claims:
        lines.append("| " + " | ".join(_cell(x) for x in (c["fig"], c["claim"], c["paper"], c["ours"],
                                                           VERDICT_MARK[c["verdict"]], c["reason"] or "—",
                                                           c["rule"])) + " |")
    lines.append("")
    for r in results:
        lines.append(f"### {r.name}")
        lines.append("")
        lines.append(f"![{r.name}]({r.name}.png)")
        lines.append("")
        p = {k: v for k, v in r.params.items() if k != "wall_time_s"}
        lines.append("Parameters: " + "; ".join(f"{k} = {v}" for k, v in p.items()))
        for note in r.notes:
            lines.append("")
            lines.append(note)
        lines.append("")
    with open(path, "w") as f:
        f.write("\n".join(lines))
