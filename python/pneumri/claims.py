"""The paper's claims (Sec. V) checked against the metrics of a controller
comparison (`pneumri compare`): per claim whether it holds, the measured
numbers, what the paper says and where, and why it fails."""

from __future__ import annotations

import math


def fmt_mm(x) -> str:
    """A length [mm] with 3 decimals, "n/a" where there is none."""
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


#: the paper's claims (Sec. V) checked by `compare`: (controller, what, limit [mm])
P2P_LIMIT_MM = {"smc1": 2.5, "smc2": 5.0, "smc3": 5.0}
FINAL_ERROR_LIMIT_MM = 1.0

#: what each claim says, in our words, with where the paper makes it
CLAIM_SOURCES = {
    "final_error": "Sec. V: the experiments show a position accuracy better than 1 mm (the MR images' resolution) after every step of Fig. 6.",
    "p2p": "Sec. V: the peak-to-peak oscillation before the slider stabilizes at the target stays below 2.5 mm for SMC I and 5 mm for SMC II and III.",
    "settled": "Sec. V: the controllers give stable position control: after each step the slider comes to rest (stick-slip ends) near the target.",
    "one_mm": "Sec. V: the 1 mm step at 50.8 mm in Fig. 6 verifies the desired 1 mm resolution.",
    "best": "Sec. V: among the three sliding-mode controllers SMC I performs best, with the more uniform step response and the smaller oscillation.",
}


def _step_name(s: dict) -> str:
    return f"{s['from_mm']:.1f} → {s['to_mm']:.1f} mm"


def claims(results: dict) -> list[tuple[str, bool, str, str, str]]:
    """The paper's claims against compare results {controller: metrics dict}:
    (claim, passed, measured, what the paper says and where, why it fails: the
    numbers that break it, empty on a PASS)."""
    from pneumri.trace import controller_label

    rows = []
    for name, limit in P2P_LIMIT_MM.items():
        m = results.get(name)
        if m is None:
            continue
        label = controller_label(name)
        steps = m["steps"]
        errs = [s["final_error_mm"] for s in steps]
        bad = [s for s in steps if s["final_error_mm"] >= FINAL_ERROR_LIMIT_MM]
        rows.append((f"{label}: final error < {FINAL_ERROR_LIMIT_MM:g} mm at every step", not bad, f"max {max(errs):.3f} mm",
                     CLAIM_SOURCES["final_error"],
                     "; ".join(f"step {_step_name(s)} ends {s['final_error_mm']:.3f} mm from the setpoint" for s in bad)))
        p2p = m["max_p2p_oscillation_mm"]
        ok = p2p is not None and p2p < limit
        over = [s for s in steps if s["p2p_oscillation_mm"] is None or s["p2p_oscillation_mm"] >= limit]
        rows.append((f"{label}: peak-to-peak oscillation before settling < {limit:g} mm", ok, f"max {fmt_mm(p2p)} mm",
                     CLAIM_SOURCES["p2p"],
                     "" if ok else "; ".join(f"step {_step_name(s)} oscillates {fmt_mm(s['p2p_oscillation_mm'])} mm peak to peak (limit {limit:g} mm)" for s in over)))
        unsettled = [s for s in steps if not s["settled"]]
        rows.append((f"{label}: every step comes to rest", m["all_settled"], f"{len(steps) - len(unsettled)}/{len(steps)} steps",
                     CLAIM_SOURCES["settled"],
                     "" if m["all_settled"] else "never at rest before the next step: " + ", ".join(_step_name(s) for s in unsettled)))
        small = [s for s in steps if 0.5 <= abs(s["to_mm"] - s["from_mm"]) <= 2.0]
        if small:
            e = small[0]["final_error_mm"]
            rows.append((f"{label}: the 1 mm step is reached within 1 mm", e < 1.0, f"error {e:.3f} mm", CLAIM_SOURCES["one_mm"],
                         "" if e < 1.0 else f"step {_step_name(small[0])} ends {e:.3f} mm from the setpoint"))
    if all(n in results for n in P2P_LIMIT_MM):
        p = {n: results[n]["max_p2p_oscillation_mm"] for n in P2P_LIMIT_MM}
        best = p["smc1"] is not None and all(v is None or p["smc1"] <= v for v in p.values())
        why = ""
        if not best:
            worst = max(results["smc1"]["steps"], key=lambda s: s["p2p_oscillation_mm"] or 0.0)
            beaten = [n for n, v in p.items() if n != "smc1" and v is not None and (p["smc1"] is None or v < p["smc1"])]
            why = (f"SMC I's largest oscillation, {fmt_mm(p['smc1'])} mm at step {_step_name(worst)}, is above "
                   + " and ".join(f"{controller_label(n)}'s largest, {fmt_mm(p[n])} mm" for n in beaten))
        rows.append(("SMC I has the smallest oscillation of the three", best,
                     ", ".join(f"{controller_label(k)} {fmt_mm(v)} mm" for k, v in p.items()), CLAIM_SOURCES["best"], why))
    return rows
