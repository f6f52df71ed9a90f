"""docs/reproduction.md, generated from the study, verification and calibration files on disk.

Design: every number in the report is read back from the CSV/JSON files the commands wrote
(`twistopt study NAME --out DIR`, `twistopt study verify-*`, `twistopt calibrate`), never
recomputed here. Each of the paper's qualitative findings (STUDIES.md) is a small judge
function of those tables returning (verdict, evidence); a study that was not run, or ran only
partly, says so instead of guessing. Nothing here imports JAX.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from twistopt.io.files import write_text_atomic
from twistopt.studies import reuse

PACKAGE_CALIBRATION = Path(__file__).resolve().parents[1] / "data" / "calibration.json"
ONSET_FRACTION = 0.1   # twist onset: first T where |twist| exceeds this fraction of its maximum


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _f(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def load_study_results(folder: Path) -> dict | None:
    """Summary rows and per-case histories of one study folder, or None if absent."""
    summary = folder / "summary.csv"
    if not summary.exists():
        return None
    rows = _read_csv(summary)
    for r in rows:
        hist = folder / "cases" / r["case"] / "history.csv"
        h = _read_csv(hist) if hist.exists() else []
        r["T"] = np.array([_f(x["temperature_K"]) for x in h])
        r["twist"] = np.array([_f(x["twist_rad"]) for x in h])
        r["moment"] = np.array([_f(x["strip_moment_Nm"]) for x in h])
        for k in ("max_twist_rad", "max_strip_moment_Nm", "max_reaction_moment_Nm", "runtime_s", "dofs"):
            r[k] = _f(r[k])
        res = folder / "cases" / r["case"] / "result.json"
        result = json.loads(res.read_text()) if res.exists() else {}
        cfg = result.get("config", {})
        source = result.get("reused_from") or {}
        r["reused_from"] = source.get("case") or r.get("reused_from") or ""
        r["source_runtime_s"] = source.get("runtime_s")
        # the code that solved this case's states (its source's, if rescaled); None before it was recorded
        r["solved_by"] = ((source.get("software") if source else result.get("software")) or {}).get("source")
        r["shear_ratio"] = cfg.get("material", {}).get("elastomer_shear_ratio")
        r["refinement"] = cfg.get("mesh", {}).get("refinement")
        r["ph"] = cfg.get("load", {}).get("ph")
        r["config"] = cfg
        r["model"] = r.get("model") or "full3d"   # summaries written before the column existed are 3-D
    meta = folder / "study.json"
    complete = meta.exists()
    planned, omitted = None, []
    if complete:
        record = json.loads(meta.read_text())
        planned = len(record["cases"])
        omitted = _omitted_values(folder.name, [c["value"] for c in record["cases"]])
    # A case whose ramp failed keeps its path on disk but takes no part in a verdict.
    failed = [r for r in rows if r.get("converged") == "False"]
    rows = [r for r in rows if r.get("converged") != "False"]
    return dict(rows=rows, failed=failed, complete=complete, planned=planned, omitted=omitted)


def _omitted_values(name: str, ran) -> list:
    """The values of configs/studies/NAME.toml that a run (`--set study.values=...`) left out."""
    from twistopt.studies.runner import STUDIES, _read_toml, study_path

    if name not in STUDIES:
        return []
    values = _read_toml(study_path(name))["study"]["values"]
    return [v for v in values if not any(v == r or _f(v) == _f(r) for r in ran)]


def onset_temperature(T, twist, fraction: float = ONSET_FRACTION) -> float:
    """First temperature at which |twist| exceeds fraction * max abs twist [K]."""
    a = np.abs(np.asarray(twist))
    if a.size == 0 or a.max() == 0:
        return float("nan")
    return float(np.asarray(T)[np.argmax(a >= fraction * a.max())])


def steepest_temperature(T, twist) -> float:
    """Midpoint of the step with the largest |d twist / dT| [K]."""
    T, tw = np.asarray(T), np.asarray(twist)
    dT = np.diff(T)
    ok = dT > 1e-9
    if not ok.any():
        return float("nan")
    rate = np.where(ok, np.abs(np.diff(tw)) / np.where(ok, dT, 1.0), -1.0)
    k = int(np.argmax(rate))
    return float(0.5 * (T[k] + T[k + 1]))


def _monotone(values, increasing=True) -> bool:
    d = np.diff(np.asarray(values, dtype=float))
    return bool(np.all(d > 0)) if increasing else bool(np.all(d < 0))


def _table(rows, key="max_twist_rad"):
    return ", ".join(f"{r['value']}: {r[key]:.4g}" for r in rows)


def _twist_text(value: float) -> str:
    # a state that never left the untwisted branch carries round-off (1e-67 rad), not a twist
    return "0 (untwisted)" if abs(value) < 1e-12 else f"{value:.4g}"


def _verdict(ok: bool) -> str:
    return "agree" if ok else "disagree"


# -------------------------------------------------------------------------- the findings
def judge_shape(s):
    rows = {int(float(r["value"])): r for r in s["rows"]}
    if not {3, 4} <= set(rows):
        return None
    tw = {n: abs(rows[n]["max_twist_rad"]) for n in rows}
    checks = {"square most": max(tw, key=tw.get) == 4, "triangle much less (< 1/2 square)": tw[3] < 0.5 * tw[4]}
    if {5, 6} <= set(rows):
        checks["5, 6 in between"] = tw[3] < min(tw[5], tw[6]) and max(tw[5], tw[6]) < tw[4]
    ev = ("max abs twist [rad] by n: " + ", ".join(f"{n}: {_twist_text(tw[n])}" for n in sorted(tw)) + "; "
          + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in checks.items())
          + ("" if {5, 6} <= set(rows) else "; pentagon/hexagon not both computed"))
    return _verdict(all(checks.values())), ev


def judge_transition(all_rows):
    """On the runs at the paper's base pH 2 (its own pH finding moves the transition up with pH);
    the evidence also gives the range over every run."""
    # only ramps that went through the transition region (up to at least 310 K) can show it
    runs = [(r.get("ph"), steepest_temperature(r["T"], r["twist"])) for r in all_rows
            if r["T"].size > 2 and r["T"].max() >= 310.0]
    runs = [(ph, t) for ph, t in runs if math.isfinite(t)]
    base = [t for ph, t in runs if ph is not None and abs(ph - 2.0) < 1e-9]
    if not base:
        return None
    temps = [t for _, t in runs]
    ok = all(300.0 <= t <= 310.0 for t in base)
    return (_verdict(ok), f"steepest twist change at {min(base):.1f}-{max(base):.1f} K over the {len(base)} runs at "
            f"pH 2 (median {np.median(base):.1f} K; criterion 300-310 K); {min(temps):.1f}-{max(temps):.1f} K over "
            f"all {len(temps)} runs")


def judge_size(s):
    rows = sorted(s["rows"], key=lambda r: _f(r["value"]))
    if len(rows) < 2:
        return None
    tw = [abs(r["max_twist_rad"]) for r in rows]
    m = [abs(r["max_strip_moment_Nm"]) for r in rows]
    ok = _monotone(tw, increasing=False) and _monotone(m)
    a = np.array([_f(r["value"]) for r in rows])
    slope = np.polyfit(np.log(a), np.log(m), 1)[0] if len(rows) > 1 else float("nan")
    return (_verdict(ok), f"max abs twist by a [um]: {', '.join(f'{x:g}: {t:.4g}' for x, t in zip(a, tw))}; "
            f"max abs moment [N m]: {', '.join(f'{x:g}: {v:.3e}' for x, v in zip(a, m))} "
            f"(moment ~ a^{slope:.2f})")


def judge_length(s):
    rows = sorted(s["rows"], key=lambda r: _f(r["value"]))
    if len(rows) < 2:
        return None
    L = np.array([_f(r["value"]) for r in rows])
    tw = np.array([abs(r["max_twist_rad"]) for r in rows])
    m = np.array([abs(r["max_strip_moment_Nm"]) for r in rows])
    per_L = tw / L
    spread_tw = float(np.ptp(per_L) / np.mean(per_L))
    spread_m = float(np.ptp(m) / np.mean(m))
    ok = spread_tw < 0.25 and spread_m < 0.25
    # not part of the verdict: the straight line through the twists says how much is made at the ends
    slope, end = np.polyfit(L, tw, 1)
    worst = float(np.max(np.abs(end + slope * L - tw)) / np.max(tw))
    return (_verdict(ok), f"max abs twist/L [rad/mm]: {', '.join(f'{x:g}: {t:.4g}' for x, t in zip(L, per_L))} "
            f"(spread {100 * spread_tw:.0f} %); max abs moment spread {100 * spread_m:.0f} % "
            f"(criterion: both < 25 %); straight-line fit twist = {end:.3g} rad + {slope:.3g} rad/mm x L "
            f"(largest residual {100 * worst:.0f} % of the largest twist)")


def judge_aspect(s):
    rows = {float(r["value"]): r for r in s["rows"]}
    if not {0.5, 1.0, 1.5} <= set(rows):
        return None
    on = {k: onset_temperature(r["T"], r["twist"]) for k, r in rows.items()}
    tw = {k: abs(r["max_twist_rad"]) for k, r in rows.items()}
    m = [abs(rows[k]["max_strip_moment_Nm"]) for k in sorted(rows)]
    checks = dict(onset=on[0.5] < 305.0 < on[1.5], peak=max(tw, key=tw.get) == 1.0, moment=_monotone(m))
    ev = (f"onset T ({int(100 * ONSET_FRACTION)} % of max) by b/c: {', '.join(f'{k:g}: {on[k]:.1f} K' for k in sorted(on))}; "
          f"max abs twist: {', '.join(f'{k:g}: {tw[k]:.4g}' for k in sorted(tw))}; "
          f"max abs moment [N m]: {', '.join(f'{v:.3e}' for v in m)}; "
          + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in checks.items()))
    return _verdict(all(checks.values())), ev


def judge_ph(s):
    rows = sorted(s["rows"], key=lambda r: _f(r["value"]))
    if len(rows) < 2:
        return None
    ph = [_f(r["value"]) for r in rows]
    on = [onset_temperature(r["T"], r["twist"]) for r in rows]
    tw = [abs(r["max_twist_rad"]) for r in rows]
    ok = _monotone(on) and _monotone(tw)
    return (_verdict(ok), f"onset T by pH: {', '.join(f'{p:g}: {t:.1f} K' for p, t in zip(ph, on))}; "
            f"max abs twist: {', '.join(f'{p:g}: {t:.4g}' for p, t in zip(ph, tw))}")


def judge_blocked(s):
    free = [r for r in s["rows"] if r["value"] == "free"]
    blocked = [r for r in s["rows"] if r["value"] != "free"]
    if not free or not blocked:
        return None
    mf, mb = abs(free[0]["max_strip_moment_Nm"]), abs(blocked[0]["max_reaction_moment_Nm"])
    mbs = abs(blocked[0]["max_strip_moment_Nm"])
    ok = mbs > mf
    return (_verdict(ok), f"max abs strip moment free {mf:.3e} N m, blocked {mbs:.3e} N m; blocked end reaction "
            f"moment {mb:.3e} N m. Waviness of the strips: not judged automatically (see the VTU snapshots)")


FINDINGS = [
    ("Shape: the square twists most, the triangle much less, pentagon and hexagon in between",
     "cross-section", judge_shape),
    ("Transition: the twist rate jumps near 305 K", "*", judge_transition),
    ("Size: smaller a twists more at fixed L; the moment grows with a", "size", judge_size),
    ("Length: twist grows about linearly with L; the moment hardly depends on L", "length", judge_length),
    ("Strip aspect: b/c = 0.5 starts below 305 K, 1.5 above; max twist near b/c = 1; moment grows with b/c",
     "strip-aspect", judge_aspect),
    ("pH: higher pH responds later and twists more", "environment", judge_ph),
    ("Blocked end: blocking raises the end moment (and the strips turn wavy)", "blocked-end", judge_blocked),
]


# -------------------------------------------------------------------------- the document
def _load_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None


STUDY_NAMES = ("cross-section", "size", "strip-aspect", "length", "environment", "blocked-end")


def _load_studies(results: Path) -> dict:
    return {name: load_study_results(results / name) for name in STUDY_NAMES}


def _findings(studies, reduced=False) -> list:
    """(finding, verdict or 'not run', evidence) for each of the paper's findings."""
    all_rows = [r for s in studies.values() if s for r in s["rows"]]
    out = []
    for text, name, judge in FINDINGS:
        if name == "*":
            res, note = judge(all_rows), ""
        else:
            s = studies.get(name)
            res = judge(s) if s else None
            note = "" if not s or s["complete"] else " (partial run: only the finished cases)"
            if s and s.get("omitted"):
                note += f" (without the config's value(s) {', '.join(map(str, s['omitted']))})"
        if res is None and reduced and name == "blocked-end":
            out.append((text, "-", "3-D only: the reduced model has no ends"))
        elif res is None:
            why = "no ramp up to 310 K on disk" if name == "*" else f"study `{name}` has no (or too few) results on disk"
            out.append((text, "not run", why))
        else:
            out.append((text, res[0] + note, res[1]))
    return out


def _wall(r) -> str:
    """Wall time of a summary row; a case rescaled from another (studies.reuse) gives its source's."""
    src = r.get("reused_from") or ""
    if not src:
        return f"{r['runtime_s']:.0f}"
    solved = r.get("source_runtime_s")
    return (f"{solved:.0f} " if solved is not None else "") + \
        f"(solved as {_solved_as(src)}; rescaled here in {r['runtime_s']:.1f})"


def _solved_as(source: str) -> str:
    """'study/case' of a rescaled case's source folder (.../STUDY/cases/CASE)."""
    return f"{Path(source).parent.parent.name}/{Path(source).name}"


def _solve_time(studies) -> tuple[float, int, int]:
    """(wall time of the distinct solves behind the rows, their count, rows rescaled from another)."""
    solves, rescaled = {}, 0
    for s in studies.values():
        for r in (s["rows"] if s else []):
            if r.get("reused_from"):
                rescaled += 1
                solves[r["reused_from"]] = r.get("source_runtime_s") or 0.0
            else:
                solves[id(r)] = r["runtime_s"]
    return sum(solves.values()), len(solves), rescaled


def _solved_by(studies) -> str:
    """The source commits of the distinct solves behind the rows, with counts ("unrecorded" for
    results written before result.json carried it)."""
    commits = {}
    for s in studies.values():
        for r in (s["rows"] if s else []):
            commits[r.get("reused_from") or id(r)] = r.get("solved_by")
    counts = {}
    for c in commits.values():
        name = _commit_name(c)
        counts[name] = counts.get(name, 0) + 1
    return ", ".join(f"{k} ({v})" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def _commit_name(source: str | None) -> str:
    """A result's software.source as the report prints it: short commit (+dirty), or 'unrecorded'."""
    return source[:7] + ("+dirty" if source.endswith("+dirty") else "") if source else "unrecorded"


def _study_tables(studies, heading="") -> list:
    L = []
    for name, s in studies.items():
        if not s:
            L += [f"### {heading}{name}", "", "Not run.", ""]
            continue
        status = "complete" if s["complete"] else "PARTIAL (run interrupted or still running)"
        if s.get("omitted"):
            status += f"; run without the config's value(s) {', '.join(map(str, s['omitted']))}"
        L += [f"### {heading}{name} ({status})", "",
              "| case | value | max twist [rad] | T at max [K] | max strip moment [N m] | max reaction moment [N m] "
              "| DOFs | snaps | wall time [s] |", "|---|---|---|---|---|---|---|---|---|"]
        for r in s["rows"]:
            L.append(f"| {r['case']} | {r['value']} | {r['max_twist_rad']:.4g} | {_f(r['T_at_max_twist_K']):.2f} | "
                     f"{r['max_strip_moment_Nm']:.3e} | {r['max_reaction_moment_Nm']:.3e} | {int(r['dofs'])} | "
                     f"{r['snaps']} | {_wall(r)} |")
        for r in s.get("failed", []):
            L.append(f"| {r['case']} | {r['value']} | FAILED | - | - | - | - | - | {r['runtime_s']:.0f} |")
        for r in s.get("failed", []):
            L.append(f"\n{r['case']}: {r['message'][:400]}")
        swept = all(r.get("model", "full3d") == "reduced" for r in s["rows"])
        fields = (f"; Hencky strain fields `{name}/cases/*/hencky_*K.vtu`"
                  + (" (the uniform state swept over the rod, no ends)" if swept else ""))
        L += ["", f"Plot: `{name}/twist_moment.png`; per-case curves `{name}/cases/*/history.csv`{fields}.", ""]
    return L


def _models(studies) -> set:
    return {r.get("model") or "full3d" for s in studies.values() if s for r in s["rows"]}


def build_report(results: Path, compare: Path | None = None) -> str:
    """The report from the 3-D study folders under ``results``; ``compare``: the same studies
    run with the reduced model (``--set model.kind=reduced``), set beside them."""
    results = Path(results)
    studies = _load_studies(results)
    other = _load_studies(Path(compare)) if compare is not None else None
    L = ["# Reproduction of Bayat et al. (2019) with twistopt", "",
         "Generated by `twistopt study report` from the result files under "
         f"`{results}`" + (f" and `{compare}`" if compare is not None else "")
         + "; every number below is read from those files. Regenerate with the commands in the last section.", ""]
    L += ["## The paper's findings beside twistopt", ""]
    mine = _findings(studies)
    if other is None:
        L += ["| finding (STUDIES.md) | verdict | twistopt computed |", "|---|---|---|"]
        L += [f"| {t} | {v} | {e} |" for t, v, e in mine]
    else:
        theirs = _findings(other, reduced=True)
        L += ["| finding (STUDIES.md) | 3-D verdict | 3-D computed | reduced verdict | reduced computed |",
              "|---|---|---|---|---|"]
        L += [f"| {t} | {v} | {e} | {v2} | {e2} |" for (t, v, e), (_, v2, e2) in zip(mine, theirs)]
    L += ["", "A verdict is a strict test of the stated trend on the computed maxima; 'disagree' "
          "means the computed numbers do not show that trend, not that the paper is wrong.", ""]
    if other is not None:
        L += _reduced_note(other)
    L += ["## Study tables", ""] + _study_tables(studies)
    if other is not None:
        L += ["## Study tables, reduced model", ""] + _study_tables(other, heading="reduced: ")
    cal_path = results / "calibration" / "calibration.json"
    cal = _load_json(cal_path)
    if cal is None:
        cal_path, cal = PACKAGE_CALIBRATION, _load_json(PACKAGE_CALIBRATION)
    L += _calibration_section(cal, cal_path, studies) + _verification_section(results)
    L += ["## Assumed parameters and their effect", "",
          "| parameter | value | source | effect |", "|---|---|---|---|",
          "| N v | 0.01 | assumed (MODEL.md) | sets NkT ~ 0.4 MPa, the gel's stiffness against the strips |",
          "| v | 1e-28 m^3 | assumed | sets kT/v ~ 40 MPa, the mixing and ionic pressure scale |",
          "| f (acid groups) | 0.05 | assumed | size of the ionic swelling: the pH shift of the transition |",
          "| pKa | 4.3 | assumed | the pH at which the ionic swelling switches on (between pH 2 and 5 here) |",
          "| c_salt | 1e-3 mol/L | assumed | screens the Donnan pressure; pH trends are qualitative |",
          "| mu_e/NkT | see calibration | calibrated to 4.837 rad | the one fitted number; its sensitivity is above |",
          "", "Known weaknesses (MODEL.md): above the transition the Afroze chi collapses the gel to phi ~ "
          "0.75-0.8, wetter than real gels; the ionic parameters are placeholders, so the pH trends are "
          "qualitative. Moments are in N m; at fixed shape ratios and L/a they scale as a^3 "
          "(GEOMETRY.md); the paper's own moment table is not comparable in absolute terms.", ""]
    L += _mesh_section(studies, cal)
    cal_level = cal["mesh"]["refinement"] if cal else 2
    study_levels = _study_levels(studies) or [cal_level]
    L += ["## Commands", "", "```",
          "twistopt study verify-swelling --out RESULTS",
          "twistopt study verify-pillar --out RESULTS",
          f"twistopt calibrate --set mesh.refinement={cal_level} --out RESULTS/calibration",
          "for s in cross-section size strip-aspect length environment blocked-end; do",
          f"  twistopt study $s --set mesh.refinement={study_levels[0]} --out RESULTS; done",
          *(["for s in cross-section size strip-aspect length environment; do",
             "  twistopt study $s --set model.kind=reduced --set mesh.refinement=2 --out REDUCED; done",
             "twistopt study report --results RESULTS --compare REDUCED --out docs"] if other is not None else
            ["twistopt study report --results RESULTS --out docs"]), "```", ""]
    return "\n".join(L)


def calibration_case_rows(cal: dict, studies: dict) -> list[tuple[str, dict]]:
    """The study cases that are the calibration's scene (`reuse.scene_key`: the dimensionless
    scene, so a rescaled case counts) at the calibrated mu_e/NkT, to the 4 digits the config keeps
    (0.8782 for 0.878198). They re-solve the calibration on the studies' code."""
    value = cal["elastomer_shear_ratio"]

    def scene(config):
        try:
            key = reuse.scene_key(config)
        except (KeyError, TypeError, ValueError, ZeroDivisionError):   # a record without a full config
            return None
        key["material"].pop("elastomer_shear_ratio", None)          # the calibration varies it
        return key

    target = scene(cal.get("config") or {})
    if target is None:
        return []
    out = []
    for name, s in studies.items():
        for r in (s["rows"] if s else []):
            ratio = r.get("shear_ratio")
            key = scene(r.get("config") or {})
            if ratio is not None and abs(ratio - value) <= 1e-4 * value and key is not None \
                    and reuse.same_scene(key, target):
                out.append((name, r))
    return out


def _calibration_section(cal, path: Path, studies: dict) -> list:
    L = ["## Calibration of mu_e/NkT", ""]
    if not cal:
        return L + ["Not run.", ""]
    L.append(f"- read from `{path.name if path == PACKAGE_CALIBRATION else path}`"
             + (" (the package default: no calibration folder under the results)" if path == PACKAGE_CALIBRATION
                else "") + f"; code that ran its ramps: {_commit_name((cal.get('software') or {}).get('source'))}")
    for name, r in calibration_case_rows(cal, studies)[:1]:
        gap = r["max_twist_rad"] / cal["target_max_twist_rad"] - 1.0
        L.append(f"- the calibration's scene at the calibrated value, re-solved by the studies "
                 f"(`{name}/{r['case']}`{', solved as ' + _solved_as(r['reused_from']) if r.get('reused_from') else ''}; "
                 f"code {_commit_name(r.get('solved_by'))}): max twist {r['max_twist_rad']:.4g} rad at "
                 f"{_f(r['T_at_max_twist_K']):.2f} K, {100 * gap:+.1f} % from the target "
                 f"{cal['target_max_twist_rad']} rad")
    L += [f"- value: **mu_e/NkT = {cal['elastomer_shear_ratio']:.4g}** (converged to the twist tolerance: "
          f"{cal['converged']}; best evaluated ratio {cal['best_evaluated_ratio']:.4g} gave "
          f"{cal['best_evaluated_twist_rad']:.4g} rad against the target {cal['target_max_twist_rad']} rad)",
          f"- sensitivity d(max twist)/d log(mu_e/NkT) = {cal['sensitivity_rad_per_log_ratio']:.3g} rad",
          f"- mesh: refinement {cal['mesh']['refinement']}, {cal['mesh']['dofs']} DOFs; mesh converged: "
          f"{cal['mesh']['mesh_converged']} ({cal['mesh']['note']})",
          *([f"- how the value was found: {cal['value_kind']}"] if cal.get("value_kind") else []),
          *([f"- **{cal['jump']['message']}**"] if cal.get("jump") else []), "",
          "| mu_e/NkT | max twist [rad] | at T [K] | snaps | wall time [s] |", "|---|---|---|---|---|"]
    for e in cal["evaluations"]:
        L.append(f"| {e['shear_ratio']:.4g} | {e['max_twist_rad']:.4g} | {e['T_at_max_K']:.2f} | {len(e['snaps'])} "
                 f"| {e['runtime_s']:.0f} |")
    return L + [""]


def _verification_section(results: Path) -> list:
    L = ["## Verification", ""]
    sw = _load_json(results / "verify-swelling" / "verify_swelling.json")
    if sw:
        for c in sw["cases"]:
            L.append(f"- free-swelling hex block, {c['mixing']} mixing, pH {sw['ph']:g}: max abs error of lambda/lambda0 "
                     f"against the scalar curve {c['max_abs_error']:.2e} over {c['steps']} steps (down to "
                     f"lambda/lambda0 = {c['min_ratio']:.3f}, across the transition)")
    else:
        L.append("- free-swelling block: not run here (it is a test: tests/test_full3d.py)")
    pi = _load_json(results / "verify-pillar" / "verify_pillar.json")
    if pi:
        for c in pi["cases"]:
            if "n" in c:
                L.append(f"- pillar shell, pH {c['ph']:g}, {c['n']}x{c['n']} hex slice ({c['dofs']} DOFs): max outer-radius "
                         f"error {c['max_outer_error']:.2e}, max hoop-stress relative error "
                         f"{(c['max_hoop_rel_error'] or float('nan')):.2e}, compared up to {c['compared_up_to_K']:g} K; "
                         f"FE final r_o/R_o {c['final_outer_ratio']:.4f}, {len(c['snaps'])} snaps")
            else:
                L.append(f"- pillar 1-D reference, pH {c['ph']:g}: {c['reference_message'][:160]}")
    else:
        L.append("- pillar shell: not run here (tests/test_pillar.py covers coarse slices up to 305 K)")
    return L + [""]


def _study_levels(studies) -> list:
    """The mesh refinement levels the study runs used, sorted."""
    return sorted({r["refinement"] for s in studies.values() if s for r in s["rows"]} - {None})


def _mesh_section(studies, cal=None) -> list:
    dofs = sorted({int(r["dofs"]) for s in studies.values() if s for r in s["rows"]})
    ratios = sorted({r["shear_ratio"] for s in studies.values() if s for r in s["rows"]} - {None})
    levels = _study_levels(studies)
    wall, solves, rescaled = _solve_time(studies)
    calibrated = cal["elastomer_shear_ratio"] if cal else None
    cal_level = cal["mesh"]["refinement"] if cal else None
    branch = ("- Past the transition refinement 1 is not even on the finer meshes' branch for the calibration's square: "
              "with mu_e/NkT = 1, refinements 2 and 3 (9,660 and 30,330 DOFs) end at -3.20 / -3.23 rad at 320 K, 0.9 % "
              "apart, and refinement 1 at +4.63 rad (`benchmarks/error_vs_time.py`, docs/measurements.md, 2026-12-21). "
              "At the calibrated mu_e/NkT = 0.8782 refinement 3 stays on refinement 2's branch: max twist +4.830 rad "
              "at 320 K against +4.919 rad at 319.03 K (-1.8 %), +4.830 against +4.711 rad at 320 K (`twistopt "
              "simulate --set mesh.refinement=3`, 30,330 DOFs, docs/measurements.md, 2026-12-21). ")
    if cal_level == 1:
        branch += ("The calibration therefore fits the coarse mesh's branch, and the study twists past ~307 K are that "
                   "mesh's, not converged values.")
    else:
        branch += (f"The calibration ran on refinement {cal_level}"
                   + (f"; the study runs on refinement {', '.join(map(str, levels))}" if levels and levels != [cal_level] else "")
                   + ". Which way the rod twists past the snap depends on the mesh and on mu_e/NkT (refinement 2 is on "
                   "the positive branch at mu_e/NkT = 0.753 .. 0.885 and on the negative one at 0.9674 and 1): the study twists "
                   "past ~307 K are one mesh's branch, not converged values.")
    return ["## Mesh and what is not converged", "",
            f"- Study runs used {', '.join(map(str, dofs)) if dofs else 'no'} DOFs (linear hexahedra, refinement "
            f"level(s) {', '.join(map(str, levels))}); total wall time of the {solves} distinct solves behind the "
            f"study cases {wall:.0f} s on 2 cores (other jobs sometimes ran at the same time: the times are upper "
            "bounds)" + (f"; {rescaled} case(s) were rescaled from a solve of the same dimensionless scene "
                         "(`twistopt study --reuse`, GEOMETRY.md scale invariance)." if rescaled else "."),
            f"- Code that solved them (git commit of src/twistopt, result.json `software.source`): {_solved_by(studies)}."
            if solves else "- No solves.",
            f"- The study runs used mu_e/NkT = {', '.join(f'{x:g}' for x in ratios) or 'n/a'} (the config default at run "
            + ("time): the calibrated value above." if calibrated is not None and ratios
               and all(abs(x - calibrated) < 5e-5 for x in ratios)
               else "time), not the calibrated value above: rerun them with the current default to compare."),
            "- None of the study numbers is mesh converged. NUMERICS.md 3: with linear hexahedra the twist converges "
            "slowly from below (an independent model was still 6-12 % low at 10k-33k DOFs); refinement "
            f"{', '.join(map(str, levels)) or '1'} is coarser, so absolute twists are low.",
            branch,
            "- Past about 307 K the gel's mixing energy is non-convex where the strips or the clamp hold it swollen "
            "(NUMERICS.md 2; the pillar reference loses ellipticity there too): paths past the snap may depend on the "
            "mesh and are not verified.", ""]


def _reduced_note(other) -> list:
    rows = [r for s in other.values() if s for r in s["rows"]]
    if not rows:
        return []
    dofs = sorted({int(r["dofs"]) for r in rows})
    levels = sorted({r["refinement"] for r in rows} - {None})
    wall = sum(r["runtime_s"] for r in rows)
    models = _models(other)
    return ["The reduced columns solve each case's uniform cross-section (GEOMETRY.md, 'Reduced model') "
            f"on section level(s) {', '.join(map(str, levels))} ({', '.join(map(str, dofs))} DOFs; "
            f"{len(rows)} ramps, {wall:.0f} s in all; model(s) {', '.join(sorted(models))}) and report "
            "theta = tau (L - l_c a) with the clamped-end correction l_c of the reduced model (docs/measurements.md "
            "gives its provenance). They have no ends: the blocked-end study is 3-D only, and the length and size "
            "trends follow from the formula and the scale invariance (tau a is the same for every a), not from a "
            "solve. Past the transition a reduced evaluation is one of several "
            "states and its section mesh moves the twist rate by up to 10 % (docs/measurements.md).", ""]


def write_report(results, out, compare=None) -> Path:
    """Write reproduction.md into folder ``out`` from the results folder (and the reduced
    model's study folder ``compare``); returns its path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(out / "reproduction.md",
                             build_report(Path(results), Path(compare) if compare else None) + "\n")
