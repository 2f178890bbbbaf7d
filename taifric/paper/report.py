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


#: figures whose rows cite the atlas (renders/atlas/ATLAS.md), and the score a verdict adds
ATLAS_FIGS = ("5", "6", "7", "8", "10")
SCORE = {"reproduces": 1.0, "partly": 0.5, "does not": 0.0}


def load_atlas(out):
    """atlas.json of ``taifric atlas --full`` (renders/atlas beside renders/paper), or None."""
    import json
    import os
    here = os.path.abspath(out)
    for up in (os.path.dirname(here), os.path.dirname(os.path.dirname(here))):
        p = os.path.join(up, "atlas", "atlas.json")
        if os.path.exists(p):
            with open(p) as f:
                data = json.load(f)
            data["path"] = os.path.relpath(os.path.join(up, "atlas", "ATLAS.md"), here)
            return data
    return None


def _fig_number(fig):
    import re
    m = re.match(r"(\d+)", str(fig))
    return m.group(1) if m else ""


def atlas_citations(atlas):
    """One short sentence per figure number (5, 6, 7, 8, 10) from the atlas's summaries."""
    if not atlas:
        return {}
    import math
    pts = atlas["points"]
    small = sorted({p["sigma"] for p in pts if 0 < p["sigma"] <= 1e-4})
    s0 = small[0] if small else None
    f0 = [d for d in atlas["f0"] if d["cls"] == "all" and d["block"] == "N2" and d["variant"] == "paper"]
    fric = lambda sig: [d["h"] for d in f0 if d["sigma"] == sig and d["positive"]]
    link = f"[atlas]({atlas['path']})"
    hc = [d for d in atlas.get("h_c2", []) if (d["block"], d["variant"], d["sigma"]) == ("N2", "paper", s0)]
    hc_txt = ""
    if hc and hc[0]["h"] is not None and math.isfinite(hc[0]["h"]):
        hc_txt = f", h_c2 = {hc[0]['h']:.3f} ± {hc[0]['err']:.3f}"
    out = {"5": f"{link} (N = 2, paper's law, all windows): F_0 > 0 at h = {fric(0.0) or 'none'} noise-free, "
                f"at h = {fric(s0) or 'none'} with σ = {s0:g}{hc_txt}; answer to the lifetime question: "
                f"{_answer(atlas)}"
           if s0 is not None else f"{link}: no small-noise points"}

    def occ(block, h, v, cls, sig):
        for p in pts:
            if (p["block"], p["variant"], p["h"], p["v"], p["sigma"]) == (block, "paper", h, v, sig):
                return p["occupation"].get(cls, 0.0)
        return math.nan

    def pooled(variant, h, v, sig):
        """The atlas point pooled over the map and its follow-up runs (rule 7a), if any."""
        for p in atlas.get("pooled", []):
            if (p["family"], p["variant"], p["h"], p["v"], p["sigma"]) == ("N2", variant, h, v, sig):
                return p
        return None

    def life(h, v, cls, sig, variant="paper"):
        p = pooled(variant, h, v, sig)
        l = p and p["lifetimes"].get(cls)
        if l:
            return (f"τ = {l['tau']:.3g} [{l['lo']:.3g}, {l['hi']:.3g}] t.u. ({l['exits']} exits, "
                    f"{p['replicas']} replicas, {p['record']:.3g} t.u. pooled)")
        for block in ("N2-long", "N2"):
            for p in pts:
                if (p["block"], p["variant"], p["h"], p["v"], p["sigma"]) == (block, "paper", h, v, sig):
                    l = p["lifetimes"].get(cls)
                    if l:
                        return f"τ = {l['tau']:.3g} [{l['lo']:.3g}, {l['hi']:.3g}] t.u. ({block})"
        return "no residence"
    if s0 is not None:
        o0, o1 = occ("N2", 1.46, 0.01, "1/3|2/3", 0.0), occ("N2", 1.46, 0.01, "1/3|2/3", s0)
        if pooled("paper", 1.46, 0.01, s0):
            o1 = pooled("paper", 1.46, 0.01, s0)["occupation"].get("1/3|2/3", 0.0)
        txt = (f"{link} (h = 1.46, v = 0.01): 1/3|2/3 in {o0:.0%} of windows noise-free, {o1:.0%} at σ = {s0:g}; "
               f"its lifetime at σ = {s0:g}: {life(1.46, 0.01, '1/3|2/3', s0)}")
        out["6"] = out["7"] = txt
        s10 = min((p["sigma"] for p in pts if p["block"] == "N10-L10" and 0 < p["sigma"] <= 1e-4), default=None)
        if s10 is not None:
            o0, o1 = occ("N10-L10", 1.3, 0.03, "3/7|4/7", 0.0), occ("N10-L10", 1.3, 0.03, "3/7|4/7", s10)
            top = [max(p["occupation"], key=p["occupation"].get) for p in pts
                   if (p["block"], p["h"], p["v"], p["sigma"]) == ("N10-L10", 1.3, 0.03, s10)]
            out["8"] = (f"{link} (N = 10, L = 10, h = 1.3, v = 0.03): 3/7|4/7 in {o0:.0%} of windows noise-free, "
                        f"{o1:.0%} at σ = {s10:g} (most windows: {top[0] if top else 'n/a'})")
    rot = pooled("rotation", 1.46, 0.01, s0) if s0 is not None else None
    if rot:
        out["10"] = (f"{link} (rotation variant, η_t = 0.1 η, h = 1.46, v = 0.01): 1/3|2/3 in "
                     f"{rot['occupation'].get('1/3|2/3', 0.0):.0%} of windows at σ = {s0:g}; its lifetime: "
                     f"{life(1.46, 0.01, '1/3|2/3', s0, 'rotation')}")
    else:
        out["10"] = f"{link}: no rotation variant in the atlas; its N = 2 paper-law rows (figs 5–7) are the nearest"
    return out


def _answer(atlas):
    """The atlas's answer (rules 1–7, map and follow-up pooled), with the map's own (rules 1–6)."""
    if atlas.get("map_answer") and atlas["map_answer"] != atlas["answer"]:
        return f"{atlas['answer']} (rules 1–7, map and follow-up runs pooled; by the map's rules 1–6 alone: " \
               f"{atlas['map_answer']})"
    return atlas["answer"]


def _long_runs(atlas):
    lr = (atlas or {}).get("long_runs") or {}
    if not lr.get("points"):
        return ""
    return (f" In its long runs ({lr['points']} points at small σ, the map pooled with its follow-up runs) the most occupied collision "
            f"state has a mean lifetime of at most {lr['tau_max']:.3g} t.u. (95 % upper bound ≤ {lr['hi_max']:.3g}): "
            "the locked states are transients that the discs keep re-entering, and the friction is the average "
            "over that intermittent collision regime, not the property of one lasting state.")


def noise_comparison(results, noisy, atlas):
    """Lines of the opening section: the claims of the noisy figures noise-free and at each σ."""
    if not noisy:
        return []
    levels = sorted(noisy)
    names = {r.name for res in noisy.values() for r in res}
    base = [c for r in results if r.name in names for c in r.claims]
    keyed = {s: {(c["fig"], c["claim"]): c for r in noisy[s] for c in r.claims} for s in levels}
    score0 = sum(SCORE[c["verdict"]] for c in base)
    scores = {s: sum(SCORE[c["verdict"]] for c in keyed[s].values()) for s in levels}
    same = sum(len({keyed[s].get((c["fig"], c["claim"]), {}).get("verdict") for s in levels}) == 1 for c in base)
    best = max(scores.values())
    which = ("the small-noise limit" if best > score0 else "the noise-free model" if score0 > best
             else "neither better than the other")
    n = len(base)
    cite = atlas_citations(atlas)
    lines = ["## Noise-free or the small-noise limit? (figs " + ", ".join(sorted((n_[3:] for n_ in names), key=int))
             + ")", "",
             f"Score (reproduces 1, partly ½) of the {n} claims of these figures: noise-free **{score0:g}**; "
             + "; ".join(f"σ = {s:g}: **{scores[s]:g}**" for s in levels)
             + f". The paper's claims match **{which}**. "
             + (f"{same} of {n} claims have the same verdict at every σ ({', '.join(f'{s:g}' for s in levels)})"
                + (": σ makes no difference over these decades, so the noisy columns are the σ → 0⁺ limit."
                   if same == n else ": σ still changes some verdicts over these decades (see the rows).")
                if len(levels) > 1 else "(one noise level only: the σ → 0⁺ limit is not shown.)"),
             ""]
    if best > score0:
        lines += ["Why: noise-free, every start funnels onto an exactly mirror-symmetric trajectory (row 6/7, "
                  "mirror symmetry) and its symmetry breaking is decided by floating-point rounding; the runs then "
                  "end in the wall trap V/v = 0 or 1 with ⟨F⟩ ∝ v. Any σ > 0, however small, keeps the discs off "
                  "that singular trajectory; they then collide and spend much of the time in the locked 1/3|2/3 "
                  "motion with a friction that does not vanish as v → 0, which is what the paper reports. "
                  + (f"The atlas asks whether those states *last*: {cite.get('5', '')}." if cite else "")
                  + _long_runs(atlas), ""]
    elif score0 > best:
        lines += ["Why: adding noise moves the runs away from the behaviour the paper reports; "
                  "see the per-row comparison below and the atlas.", ""]
    lines += ["| fig | claim | noise-free | " + " | ".join(f"σ = {s:g}" for s in levels) + " | atlas |",
              "| --- | --- | --- | " + " | ".join("---" for _ in levels) + " | --- |"]
    for c in base:
        cells = [VERDICT_MARK[c["verdict"]]] + [VERDICT_MARK[keyed[s][(c["fig"], c["claim"])]["verdict"]]
                                                if (c["fig"], c["claim"]) in keyed[s] else "—" for s in levels]
        lines.append("| " + " | ".join(_cell(x) for x in [c["fig"], c["claim"]] + cells
                                       + [cite.get(_fig_number(c["fig"]), "—")]) + " |")
    lines += ["", "Each noisy run has its own report: "
              + ", ".join(f"[σ = {s:g}](noise/{s:.0e}/REPORT.md)" for s in levels), ""]
    return lines


def write(results, path, mode, wall, times=None, ensembles=None, wall_label="wall time", noise=0.0,
          noisy=None, atlas=None):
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
    ]
    if noise > 0:
        lines += [f"**Every run of this report has white noise σ = {noise:g}** on the velocities (taifric.noise); "
                  "the noise-free report is two folders up.", ""]
    lines += noise_comparison(results, noisy, atlas)
    lines += [
        f"- mode: **{mode}**" + (" (short runs: fewer points, replicas and shorter stages than the paper; "
                                 "numbers are indicative)" if mode == "quick" else " (the paper's lengths)"),
        f"- {wall_label}: **{wall:.0f} s** ({wall / 60:.1f} min) for {len(results)} figures"
        + (f", {ensembles} ensemble runs" if ensembles else ""),
        f"- taifric {taifric.__version__}, {runtime.settings().get('arch')} {runtime.settings().get('precision')}, "
        f"engine commit {engine_commit()}, python {platform.python_version()}, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
        f"- claims: {n}; reproduces {counts['reproduces']}, partly {counts['partly']}, "
        f"does not {counts['does not']}",
        "",
        "Verdicts follow the rule stated in each row (never tuned to the paper); a row's rule text is written from "
        "the same rule object that decides its verdict (taifric/paper/claims.py), so the two cannot differ. "
        "\"ours\" gives the value with "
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
    cite = atlas_citations(atlas)
    lines += ["| fig | claim | paper | ours | verdict | reason | rule |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in claims:
        reason = c["reason"] or "—"
        if _fig_number(c["fig"]) in cite:
            reason += "; " + cite[_fig_number(c["fig"])]
        lines.append("| " + " | ".join(_cell(x) for x in (c["fig"], c["claim"], c["paper"], c["ours"],
                                                           VERDICT_MARK[c["verdict"]], reason,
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
