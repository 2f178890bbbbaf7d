"""ATLAS.md, atlas.json and the figures of ``taifric atlas`` (from taifric.atlas summaries)."""
from __future__ import annotations

import json
import math
import os

import numpy as np

from . import atlas as A
from . import states


def _g(x, digits=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "∞" if x == math.inf else "n/a"
    return f"{x:.{digits}g}"


def _sig(s):
    return "0" if s == 0 else f"{s:.0e}"


def _life(life):
    return f"{_g(life['tau'])} [{_g(life['lo'])}, {_g(life['hi'])}]"


def dominant(p):
    occ = p["occupation"]
    if not occ:
        return "n/a"
    return max(occ, key=occ.get)


def _answer_line(answer, long_lived, undecided, label):
    if answer == "YES":
        found = sorted({(r["block"], r["variant"], r["h"], r["v"], r["cls"]) for r in long_lived if r["F0_positive"]})
        return f"**{label}: YES** — " + "; ".join(f"{b} {var} h={h} v={v}: {c}" for b, var, h, v, c in found)
    if answer == "NO":
        return (f"**{label}: NO** — at small noise every collision-sustained class seen is short-lived (95 % upper "
                f"bound of its mean lifetime < {A.LONG_LIFE:g} t.u.) or has no F_0 > 0")
    single = sum(r["residences"] <= 1 for r in undecided)
    return (f"**{label}: UNDECIDED at these run lengths** — no collision class at small noise is shown to live "
            f"≫ 10^4 t.u., but {len(undecided)} (point, class) lifetime intervals straddle {A.LONG_LIFE:g} t.u. "
            f"({single} of them classes seen in a single residence, whose interval no run length alone can close)")


def _main_class(p):
    """The most occupied collision class of a point and its lifetime (or (None, None))."""
    coll = {c: f for c, f in p["occupation"].items() if states.is_collision_state(c)}
    if not coll:
        return None, None
    c = max(coll, key=coll.get)
    return c, p["lifetimes"].get(c)


def write_report(out, mode, blocks, runs, points, wall, sessions=None):
    follow_names = {b.name for b in blocks if b.followup}
    f0 = A.f0_table(points)
    map_points = [p for p in points if p["block"] not in follow_names]
    map_answer, map_long, map_undecided, _ = A.verdict(map_points, f0)
    followed = any(r["block"] in follow_names for r in runs)
    if followed:  # rule 7: points pooled over each family's blocks, rare classes set aside
        pooled = A.pooled_points(runs)
        pf0 = A.f0_table(pooled)
        answer, long_lived, undecided, rare = A.verdict(pooled, pf0, rare_rule=True)
    else:
        pooled, pf0, rare = [], {}, []
        answer, long_lived, undecided = map_answer, map_long, map_undecided
    hc2 = A.h_c2(points, f0)
    figs = figures(out, [p for p in points if p["block"] not in follow_names], f0)
    if pooled:
        figs += pooled_figures(out, pooled)
    steps = sum(r["particle_steps"] for r in runs)
    lines = ["# taifric atlas: do collision-sustained locking states live?", ""]
    q = ("**Question**: is there any (h, v, variant) where a collision-sustained state with F_0 > 0 lives "
         "≫ 10^4 t.u. at small noise, and which?")
    lines += [q, ""]
    small_pooled = [p for p in pooled if 0 < p["sigma"] <= A.SMALL_NOISE]
    if followed:
        ans = _answer_line(answer, long_lived, undecided, "Answer (rules 1–7: the map pooled with its follow-up runs)")
        ans += "."
        for fam in sorted({p["block"] for p in small_pooled}):
            fp = [p for p in small_pooled if p["block"] == fam]
            mains = [(p, *_main_class(p)) for p in fp]
            mains = [(p, c, l) for p, c, l in mains if l is not None]
            closed = sum(1 for p in fp for c, l in p["lifetimes"].items()
                         if states.is_collision_state(c) and l["hi"] < A.LONG_LIFE)
            n_rare = sum(r["block"] == fam for r in rare)
            n_und = sum(r["block"] == fam for r in undecided)
            n_long = sum(r["block"] == fam for r in long_lived)
            ans += (f" **{fam}** ({', '.join(sorted({p['variant'] for p in fp}))}; {len(fp)} points at small σ, "
                    f"{min(p['record'] for p in fp):.3g}–{max(p['record'] for p in fp):.3g} t.u. of record each): "
                    f"{closed} (point, collision class) lifetimes close below {A.LONG_LIFE:g} t.u.")
            if mains:
                finite = [l["tau"] for _, _, l in mains if math.isfinite(l["tau"])]
                top = max(mains, key=lambda m: m[2]["hi"])
                ans += (f"; the most occupied collision class of each point has τ = "
                        f"{_g(min(finite)) if finite else 'n/a'}–{_g(max(finite)) if finite else 'n/a'} t.u."
                        + (f" (and {len(mains) - len(finite)} without an exit)" if len(finite) < len(mains) else "")
                        + f", the largest 95 % upper bound {_g(top[2]['hi'])} t.u. ({top[1]} at h={top[0]['h']} "
                        f"v={top[0]['v']} σ={_sig(top[0]['sigma'])} {top[0]['variant']})")
            ans += (f"; {n_rare} rare (rule 7b), {n_und} still straddle 10^4 t.u."
                    + (f", {n_long} live ≫ 10^4 t.u." if n_long else "") + ".")
        lines += [ans, "",
                  _answer_line(map_answer, map_long, map_undecided,
                               "Map answer (rules 1–6 alone, as fixed before the results; follow-up blocks left out)")
                  + ".", ""]
    else:
        lines += [_answer_line(answer, long_lived, undecided, "Answer") + ".", ""]
    if small_pooled:
        lines += ["Pooled points at small noise (rule 7a: every block of the family; the collision class with the most "
                  "windows, its lifetime, ⟨F⟩ of its windows and its F_0 from the pooled v points):", "",
                  "| family | variant | h | v | σ | replicas | record (t.u.) | class | occupation | τ [95 %] (t.u.) | "
                  "exits | ⟨F⟩ class | F_0 class | kind |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for p in sorted(small_pooled, key=lambda p: (p["block"], p["variant"], p["h"], p["v"], p["sigma"])):
            c, life = _main_class(p)
            if c is None:
                lines.append(f"| {p['block']} | {p['variant']} | {p['h']} | {p['v']} | {_sig(p['sigma'])} | "
                             f"{p['replicas']} | {p['record']:.3g} | none | | | | | | |")
                continue
            d = pf0.get((p["block"], p["variant"], p["h"], p["sigma"], c))
            kind = ("long" if life["lo"] >= A.LONG_LIFE else "short" if life["hi"] < A.LONG_LIFE
                    else "rare" if A.is_rare(life, p["record"]) else "undecided")
            lines.append(f"| {p['block']} | {p['variant']} | {p['h']} | {p['v']} | {_sig(p['sigma'])} | "
                         f"{p['replicas']} | {p['record']:.3g} | {c} | {p['occupation'][c]:.0%} | {_life(life)} | "
                         f"{life['exits']} | {_g(p['F_class'][c][0])} | "
                         f"{(_g(d['F0']) + ' ± ' + _g(d['err'], 2)) if d else 'n/a'} | {kind} |")
        lines.append("")
        for title, rows in (("Rare classes (rule 7b: one residence, ended, < 1 % of the point's record)", rare),
                            ("Still undecided after the follow-up", undecided),
                            ("Long-lived after the follow-up", long_lived)):
            if not rows:
                continue
            lines += [f"{title}:", "", "| family | variant | h | v | σ | class | τ [95 %] (t.u.) | exposure (t.u.) | "
                      "F_0 of the class |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
            for r in rows:
                lines.append(f"| {r['block']} | {r['variant']} | {r['h']} | {r['v']} | {_sig(r['sigma'])} | "
                             f"{r['cls']} | {_g(r['tau'])} [{_g(r['lo'])}, {_g(r['hi'])}] | {_g(r['exposure'])} | "
                             f"{_g(r['F0'])} ± {_g(r['F0_err'])} |")
            lines.append("")
        dup = sum(p["duplicates"] for p in pooled)
        lines += [f"Pooling: {len(pooled)} points from {len({b for p in pooled for b in p['blocks']})} blocks; "
                  f"{dup} replicas repeated another (one trajectory twice: their first {A.TWIN_WINDOWS} windows agree to "
                  f"{A.TWIN_RTOL:g}) and were counted once, with the longer record.", ""]
    long_names = {b.name for b in blocks if b.name != b.family and not b.followup and b.t_end >= 5000}
    longs = [p for p in points if p["block"] in long_names]
    # the most occupied collision class of every long record at small σ (pooled points with a follow-up)
    main = [l for p in (small_pooled if followed else [p for p in longs if 0 < p["sigma"] <= A.SMALL_NOISE])
            for l in [_main_class(p)[1]] if l is not None]
    if longs and not followed:
        lines += ["Long runs (replicas × windows at one v; the collision class with the most windows, its lifetime "
                  "and ⟨F⟩ of all windows):", "",
                  "| block | variant | h | v | σ | reps × windows | class | occupation | τ [95 %] (t.u.) | exits | ⟨F⟩ |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for p in sorted(longs, key=lambda p: (p["variant"], p["h"], p["v"], p["sigma"])):
            coll = {c: f for c, f in p["occupation"].items() if states.is_collision_state(c)}
            if not coll:
                continue
            c = max(coll, key=coll.get)
            life = p["lifetimes"].get(c)
            lines.append(f"| {p['block']} | {p['variant']} | {p['h']} | {p['v']} | {_sig(p['sigma'])} | "
                         f"{p['replicas']} × {p['windows']} | {c} | {coll[c]:.0%} | "
                         f"{_life(life) if life else 'n/a'} | {life['exits'] if life else 0} | "
                         f"{_g(p['F_all'][0])} ± {_g(p['F_all'][1], 2)} |")
        lines.append("")
    # the longest-lived collision classes at small noise
    best = []
    for p in points:
        if 0 < p["sigma"] <= A.SMALL_NOISE:
            for cls, life in p["lifetimes"].items():
                if states.is_collision_state(cls):
                    best.append((life["lo"], life["tau"], p, cls, life))
    best.sort(key=lambda b: (-b[0], -b[1] if math.isfinite(b[1]) else -1e300))
    if best:
        lo, tau, p, cls, life = best[0]
        lines += [f"Longest-lived collision class at small noise: {cls} at {p['block']} {p['variant']} h={p['h']} "
                  f"v={p['v']} σ={_sig(p['sigma'])}: τ = {_life(life)} t.u. (exposure {_g(life['exposure'])} t.u., "
                  f"{life['exits']} exits, longest residence {_g(life['longest'])} t.u.).", ""]
    fric = sorted({(k[0], k[1], k[2], k[3]) for k, d in f0.items() if k[4] == "all" and d["positive"]})
    small = [k for k in fric if 0 < k[3] <= A.SMALL_NOISE]
    zero = [k for k in fric if k[3] == 0]
    lines += [f"Friction without a lasting state: the all-window ⟨F⟩ has F_0 > 0 at small noise at "
              f"{len(small)} of {sum(1 for k, d in f0.items() if k[4] == 'all' and 0 < k[3] <= A.SMALL_NOISE)} "
              f"(block, variant, h, σ) and noise-free at {len(zero)} of "
              f"{sum(1 for k, d in f0.items() if k[4] == 'all' and k[3] == 0)}: "
              + (", ".join(f"{b} {var} h={h} σ={_sig(s)}" for b, var, h, s in small) or "none") + ".", ""]
    lines += [f"- mode: **{mode}**; wall time **{wall:.0f} s** ({wall / 60:.1f} min) on this machine "
              f"(2 shared cores); {steps / 1e9:.2f} G particle-steps ({steps / max(wall, 1e-9) / 1e6:.2f} M/s)"
              + (" in " + "; ".join(
                  f"{s['wall']:.0f} s for {', '.join(s['blocks'])}" + (" ‖" if s.get("process") else "")
                  for s in sessions)
                 + ("; ‖: follow-up sessions that ran at the same time, as one-thread processes on the loaded machine "
                    "(the wall time above is their sum)" if any(s.get("process") for s in sessions) else "")
                 if sessions and len(sessions) > 1 else ""),
              f"- noise: σ per velocity component, dv = F/m dt + σ dW (taifric.noise); the same stream at every σ "
              "of a replica (common random numbers), so σ-to-σ differences are pathwise", ""]
    lines += ["## Rules (fixed in taifric/atlas.py before the results)", ""] + [f"{i + 1}. {r}" for i, r in
                                                                                  enumerate(A.RULES)] + [""]
    lines += ["Rule 7, declared (commit c29ba69, taifric/atlas.py FOLLOWUP_RULES) after the map's results and "
              "before the follow-up runs it judges; rules 1–6 unchanged:", ""]
    lines += ["7. " + " ".join(A.FOLLOWUP_RULES), ""]
    if followed:
        lines += [A.FOLLOWUP_HISTORY, ""]
    lines += ["Note on rule 1 (seen after the run; the rules are unchanged): a window with one disc held by each "
              "wall (V/v = 0 and 1) is \"other\", not \"0|1\", since the discs are not at the same fraction; the "
              "occupation of 0|1 is therefore a lower bound of the trapped time. The lifetime question concerns the "
              "collision classes and is not affected.", ""]
    lines += ["## h_c2 (end of collision friction, all-window F_0 > 0)", "",
              "| block | variant | σ | h with F_0 > 0 | h_c2 |", "| --- | --- | --- | --- | --- |"]
    hc2_rows = sorted(hc2.items()) + sorted(((f"{b} (pooled)", var, sig), d)
                                            for (b, var, sig), d in (A.h_c2(pooled, pf0) if pooled else {}).items())
    for (b, var, sig), (h, e, pos) in hc2_rows:
        txt = "n/a" if not math.isfinite(h) else (f"≥ {h}" if e == math.inf else f"{h:.3f} ± {e:.3f}")
        lines.append(f"| {b} | {var} | {_sig(sig)} | {', '.join(map(str, pos)) or '—'} | {txt} |")
    lines += ["", "(paper: h_c2 ≈ 1.55 for N = 2)", ""]
    if long_lived or undecided:
        lines += ["## Collision classes at small noise whose lifetime reaches 10^4 t.u. (long) or might (undecided)",
                  "", "| block | variant | h | v | σ | class | τ [95 %] (t.u.) | F_0 of the class | kind |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for kind, rows in (("long", long_lived), ("undecided", undecided)):
            for r in rows:
                lines.append(f"| {r['block']} | {r['variant']} | {r['h']} | {r['v']} | {_sig(r['sigma'])} | {r['cls']} "
                             f"| {_g(r['tau'])} [{_g(r['lo'])}, {_g(r['hi'])}] | {_g(r['F0'])} ± {_g(r['F0_err'])} "
                             f"| {kind} |")
        lines.append("")
    lines += ["## Figures", ""] + [f"![{os.path.basename(f)}]({os.path.basename(f)})" for f in figs] + [""]
    lines += ["## Every point", "",
              "Occupation: fraction of windows (after the first 20 %) per class; ⟨F⟩ over those windows; "
              "T_kin: the window kinetic temperature (velocity variance about the drift per degree of freedom). "
              "Lifetimes τ [95 %] of the collision classes and of 0|1.", "",
              "| block | variant | h | v | σ | reps × windows | occupation | ⟨F⟩ all | ⟨F⟩ per class | T_kin | lifetimes (t.u.) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for p in sorted(points, key=lambda p: (p["block"], p["variant"], p["h"], p["v"], p["sigma"])):
        occ = ", ".join(f"{c} {f:.0%}" for c, f in sorted(p["occupation"].items(), key=lambda kv: -kv[1]))
        fc = ", ".join(f"{c} {_g(F)}" for c, (F, e, n) in p["F_class"].items() if c != "other")
        life = ", ".join(f"{c} {_life(l)}" for c, l in p["lifetimes"].items() if c not in ("other",))
        lines.append(f"| {p['block']} | {p['variant']} | {p['h']} | {p['v']} | {_sig(p['sigma'])} | {p['replicas']} × "
                     f"{p['windows']} | {occ} | {_g(p['F_all'][0])} ± {_g(p['F_all'][1], 2)} | {fc} | "
                     f"{_g(p['temperature'], 2)} | {life} |")
    lines += ["", "## F_0 per (block, variant, h, σ)", "", "| block | variant | h | σ | class | v | ⟨F⟩ | F_0 | F_0 > 0 |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for k, d in sorted(f0.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2], kv[0][3], kv[0][4] != "all", kv[0][4])):
        b, var, h, s, cls = k
        lines.append(f"| {b} | {var} | {h} | {_sig(s)} | {cls} | {', '.join(map(str, d['v']))} | "
                     f"{', '.join(_g(x) for x in d['F'])} | {_g(d['F0'])} ± {_g(d['err'], 2)} | "
                     f"{'yes' if d['positive'] else 'no'} |")
    lines += ["", "## Grid", ""]
    for b in blocks:
        lines.append(f"- {b.name}: N = {b.particles}, L = {b.box_length}, h = {list(b.heights)}, v = {list(b.velocities)}, "
                     f"σ = {list(b.sigmas)}, variants {list(b.variants)}, starts {list(b.starts)} × {b.seeds} seed(s), "
                     f"{b.t_end:g} t.u. per run (windows of {A.WINDOW_PERIODS:g}/v)"
                     + (f"; simulated only at h = {list(b.run_heights)} (streams and settled starts as the map's)"
                        if b.run_heights else "") + ("; follow-up (rule 7)" if b.followup else ""))
    lines += ["", "Starts: *paper* = the paper's positions (docs/MODEL.md default) perturbed by ±1e-3 (seeded); *settled* "
              "= random placement with the least overlap of 400 candidates, relaxed 20 t.u. at v = 0, at rest.", ""]
    with open(os.path.join(out, "ATLAS.md"), "w") as fh:
        fh.write("\n".join(lines))
    data = dict(mode=mode, wall=wall, answer=answer, map_answer=map_answer, rules=A.RULES,
                followup_rules=A.FOLLOWUP_RULES, rare=rare,
                pooled=[{k: v for k, v in p.items() if k != "labels"} for p in pooled],
                pooled_f0=[dict(zip(("block", "variant", "h", "sigma", "cls"), k), **d) for k, d in pf0.items()],
                h_c2=[dict(block=b, variant=var, sigma=sig, h=h, err=e, positive=pos)
                      for (b, var, sig), (h, e, pos) in sorted(hc2.items())],
                long_runs=dict(points=len(main), tau_max=max((l["tau"] for l in main), default=None),
                               hi_max=max((l["hi"] for l in main), default=None)),
                points=[{k: v for k, v in p.items() if k != "labels"} for p in points],
                f0=[dict(zip(("block", "variant", "h", "sigma", "cls"), k), **d) for k, d in f0.items()],
                long_lived=long_lived, undecided=undecided)
    with open(os.path.join(out, "atlas.json"), "w") as fh:
        json.dump(data, fh, separators=(",", ":"), default=_json)
    return answer


def _json(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


# ---------------------------------------------------------------------- figures
def _save(fig, out, name, made):
    """Write ``fig`` as out/name (110 dpi), close it, and add its path to ``made``."""
    import matplotlib.pyplot as plt
    path = os.path.join(out, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    made.append(path)


def figures(out, points, f0):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    blocks = sorted({p["block"] for p in points})
    for b in blocks:
        pts = [p for p in points if p["block"] == b]
        variants = sorted({p["variant"] for p in pts})
        sigmas = sorted({p["sigma"] for p in pts})
        hs = sorted({p["h"] for p in pts})
        vs = sorted({p["v"] for p in pts})
        classes = sorted({dominant(p) for p in pts}, key=states._order)
        cmap = plt.get_cmap("tab10")
        colour = {c: cmap(i % 10) for i, c in enumerate(classes)}
        # phase map: dominant class per (h, v), ⟨F⟩ written in the cell, one panel per (variant, σ)
        fig, axes = plt.subplots(len(variants), len(sigmas), figsize=(3.2 * len(sigmas), 2.6 * len(variants)),
                                 squeeze=False)
        for i, var in enumerate(variants):
            for j, s in enumerate(sigmas):
                ax = axes[i][j]
                for p in pts:
                    if p["variant"] != var or p["sigma"] != s:
                        continue
                    x, y = hs.index(p["h"]), vs.index(p["v"])
                    ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color=colour[dominant(p)]))
                    ax.text(x, y, _g(p["F_all"][0], 2), ha="center", va="center", fontsize=7)
                ax.set_xlim(-0.5, len(hs) - 0.5)
                ax.set_ylim(-0.5, len(vs) - 0.5)
                ax.set_xticks(range(len(hs)), [str(h) for h in hs], fontsize=6, rotation=90)
                ax.set_yticks(range(len(vs)), [str(v) for v in vs], fontsize=7)
                ax.set_title(f"{var}, σ = {_sig(s)}", fontsize=8)
        handles = [plt.Rectangle((0, 0), 1, 1, color=colour[c]) for c in classes]
        fig.legend(handles, classes, loc="lower center", ncol=min(len(classes), 6), fontsize=7)
        fig.suptitle(f"{b}: dominant locking class (colour) and ⟨F⟩ (numbers); x: h, y: v", fontsize=9)
        fig.tight_layout(rect=(0, 0.08, 1, 0.95))
        _save(fig, out, f"phase_{b}.png", made)
        # occupation of collision classes and of the trap against σ, per h (smallest v)
        fig, axes = plt.subplots(1, len(variants), figsize=(4.5 * len(variants), 3.2), squeeze=False)
        for i, var in enumerate(variants):
            ax = axes[0][i]
            for h in hs:
                ys_c, ys_t = [], []
                for s in sigmas:
                    p = [q for q in pts if q["variant"] == var and q["sigma"] == s and q["h"] == h and q["v"] == vs[0]]
                    occ = p[0]["occupation"] if p else {}
                    ys_c.append(sum(f for c, f in occ.items() if states.is_collision_state(c)))
                    ys_t.append(occ.get(states.TRAPPED, 0.0))
                line, = ax.plot(range(len(sigmas)), ys_c, "o-", label=f"h={h}")
                ax.plot(range(len(sigmas)), ys_t, "x--", color=line.get_color())
            ax.set_xticks(range(len(sigmas)), [_sig(s) for s in sigmas])
            ax.set_xlabel("σ")
            ax.set_ylabel("fraction of windows")
            ax.set_title(f"{b} {var}, v = {vs[0]}: collision classes (o), trap 0|1 (x)", fontsize=8)
            ax.legend(fontsize=6)
        fig.tight_layout()
        _save(fig, out, f"occupation_{b}.png", made)
        # survival curves of the collision classes (pooled), per σ, per h at the smallest v
        fig, axes = plt.subplots(1, len(variants), figsize=(4.5 * len(variants), 3.2), squeeze=False)
        for i, var in enumerate(variants):
            ax = axes[0][i]
            for p in pts:
                if p["variant"] != var or p["v"] != vs[0] or p["sigma"] == 0:
                    continue
                res = states.residences(p["labels"], p["window"])
                d = np.concatenate([res[c][0] for c in res if states.is_collision_state(c)] or [np.zeros(0)])
                c = np.concatenate([res[c][1] for c in res if states.is_collision_state(c)] or [np.zeros(0, bool)])
                if d.size == 0:
                    continue
                t, S = states.kaplan_meier(d, c)
                ax.step(t, S, where="post", label=f"h={p['h']} σ={_sig(p['sigma'])}")
            ax.set_xlabel("residence time (t.u.)")
            ax.set_ylabel("survival")
            ax.set_title(f"{b} {var}, v = {vs[0]}: collision classes", fontsize=8)
            ax.legend(fontsize=5)
        fig.tight_layout()
        _save(fig, out, f"survival_{b}.png", made)
        # ⟨F⟩(v) of all windows per h, σ = 0 (dashed) against the noisy runs (solid)
        fig, axes = plt.subplots(1, len(variants), figsize=(4.5 * len(variants), 3.2), squeeze=False)
        for i, var in enumerate(variants):
            ax = axes[0][i]
            for h in hs:
                col = None
                for s in sigmas:
                    d = f0.get((b, var, h, s, "all"))
                    if not d:
                        continue
                    line, = ax.plot(d["v"], d["F"], "--" if s == 0 else "-", marker="o", ms=3, color=col,
                                    label=f"h={h}" if col is None else None)
                    col = line.get_color()
            ax.set_xlabel("v")
            ax.set_ylabel("⟨F⟩ (all windows)")
            ax.set_yscale("symlog", linthresh=0.1)
            ax.set_title(f"{b} {var}: dashed σ = 0, solid σ > 0", fontsize=8)
            ax.legend(fontsize=6)
        fig.tight_layout()
        _save(fig, out, f"friction_{b}.png", made)
    return made


def pooled_figures(out, pooled):
    """Rule 7's evidence: the mean lifetime (95 % interval) of each point's most occupied
    collision class against h, per family and variant, with the 10^4 t.u. line; and the
    Kaplan–Meier survival of the collision classes of the pooled small-σ points."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    small = [p for p in pooled if 0 < p["sigma"] <= A.SMALL_NOISE]
    panels = sorted({(p["block"], p["variant"]) for p in small})
    if not panels:
        return made
    fig, axes = plt.subplots(1, len(panels), figsize=(3.3 * len(panels), 3.0), squeeze=False, sharey=True)
    for ax, (fam, var) in zip(axes[0], panels):
        pts = [p for p in small if (p["block"], p["variant"]) == (fam, var)]
        series = sorted({(p["v"], p["sigma"]) for p in pts})
        for k, (v, sig) in enumerate(series):
            rows = sorted((p for p in pts if (p["v"], p["sigma"]) == (v, sig)), key=lambda p: p["h"])
            hs, tau, lo, hi = [], [], [], []
            for p in rows:
                c, life = _main_class(p)
                if life is None:
                    continue
                hs.append(p["h"] + 0.002 * (k - len(series) / 2))
                t = life["tau"] if math.isfinite(life["tau"]) else life["lo"]
                tau.append(t)
                lo.append(t - life["lo"])
                hi.append((life["hi"] if math.isfinite(life["hi"]) else 1e6) - t)
            if hs:
                ax.errorbar(hs, tau, yerr=[lo, hi], fmt="o", ms=3, capsize=2, label=f"v={v} σ={_sig(sig)}")
        ax.axhline(A.LONG_LIFE, color="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel("h")
        ax.set_title(f"{fam} {var}", fontsize=8)
        ax.legend(fontsize=5)
    axes[0][0].set_ylabel("τ of the main collision class (t.u.)")
    fig.suptitle("pooled points (rule 7a): mean lifetime, 95 % interval; dashed: 10^4 t.u.", fontsize=8)
    fig.tight_layout()
    _save(fig, out, "lifetime_pooled.png", made)
    fig, axes = plt.subplots(1, len(panels), figsize=(3.3 * len(panels), 3.0), squeeze=False, sharey=True)
    for ax, (fam, var) in zip(axes[0], panels):
        for v in sorted({p["v"] for p in small if (p["block"], p["variant"]) == (fam, var)}):
            d, c = [], []
            for p in small:
                if (p["block"], p["variant"], p["v"]) != (fam, var, v):
                    continue
                for cls, (dd, cc) in states.residences(p["labels"], p["window"]).items():
                    if states.is_collision_state(cls):
                        d.append(dd)
                        c.append(cc)
            if d:
                t, S = states.kaplan_meier(np.concatenate(d), np.concatenate(c))
                ax.step(t, S, where="post", label=f"v={v}")
        ax.axvline(A.LONG_LIFE, color="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel("residence time (t.u.)")
        ax.set_title(f"{fam} {var}: collision classes, every h, small σ", fontsize=7)
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel("survival")
    fig.tight_layout()
    _save(fig, out, "survival_pooled.png", made)
    return made
