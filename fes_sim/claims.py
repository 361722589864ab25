"""The paper's findings as claims a study can check, each in the paper's own words.

Every claim carries `paper` (a quote of Riener & Fuhr 1998), `section`, `kind` ("paper": the
paper states it; "interpretation": this project's reading where the paper gives no number),
`criterion` (how it is measured here), `measured`, `pass`, and, where it fails, `reason`: a
sentence built from the measured numbers (never a stock excuse).  The two kinds are listed and
counted apart (`count`).

How a claim is judged (MODEL.md "How to judge a claim"): the paper's words and no more; a
"significant" reduction is one of at least SIGNIFICANT (relative); effects under errors or
noise are judged against the nominal run of the same strategy; movements are compared on
physical measures (arm impulse, standing arm force, COP within the foot, COM behind the heel),
never on a sum of final angles; one claim per finding; "arm forces reduced" is about the
movement as a whole (the arm impulse), the legs carrying the body in standing is its own claim.

Inputs: `r` metrics by run id (fes_sim.metrics.compute_metrics), `extra` study-only figures by
run id (fes_sim.cases._extra), `groups` the robustness and noise summaries.  Run ids: none,
open_loop, chrelms, pdmr, pdmr_fmax100, chrelms_integrator, other_chrelms, other_pdmr.
"""
from __future__ import annotations

from typing import Callable

#: Thresholds of the criteria (each documented where it is used).
FULLY_EXTENDED_DEG = 5.0
ALIGNED_DEG = 10.0
LEGS_FULL = 0.9
BUCKLE_MIN_DEG = 10.0
NO_BUCKLE_DEG = 5.0
#: A reduction is "significant" when it is at least this fraction of the baseline [-].
SIGNIFICANT = 0.25
#: "the ankle almost remains constant": its range in early rising at most this [deg], while hip
#: and knee each extend by at least EXTENDS_DEG, "synchronously": the correlation of the knee's
#: and the hip's extension rates in early rising at least SYNCHRONOUS [-].
ANKLE_CONSTANT_DEG = 5.0
EXTENDS_DEG = 10.0
SYNCHRONOUS = 0.7
#: "only a small portion of the body weight": legs below this fraction of half body weight [-].
SMALL_PORTION = 0.5
#: "the knee slightly flexes": a re-flexion within 0.5 s of the deficit turning positive of at
#: least 0.5 and at most SLIGHT_DEG [deg].
SLIGHT_DEG = 10.0
#: "the ankle joint goes back into the desired dorsiflexion": at least this [deg] towards it.
DORSIFLEXION_DEG = 2.0
#: "still satisfactory": at least this share of the runs stands as the nominal criterion asks.
SATISFACTORY_SHARE = 0.8
#: Sensor noise, per strategy the measure its input carries the noise into, and the factor over
#: the noise-free run that counts as "strongly decrease the quality": PDMR reads angles and rates
#: (rates differentiated from noisy angles: wrong moments the arms must make up, its effort
#: rises); CHRELMS reads the handle loads (noisy loads go straight into the moments it asks for:
#: its movement gets rough).
NOISE_MEASURES = {"pdmr": ("arm_force_mean_standing_n", 2.0), "chrelms": ("joint_accel_rms_deg_s2", 1.5)}
#: A peak arm force "below" arm only's: at most this fraction of it (both at the 330 N limit of
#: the arm model is no reduction) [-].
PEAK_BELOW = 0.95
#: Wind-up of an integrating H(z): channels saturated at least this share of the time [-].
WINDUP_SATURATED = 0.10


def _aligned(m: dict, limit: float = ALIGNED_DEG) -> bool:
    return bool(m["stood_up"]) and all(abs(v) <= limit for v in m["final_angles_deg"].values())


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _num(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x, fmt)


class _Claims:
    """Collects claims; `add` evaluates one, `reason` is only called when it fails."""

    def __init__(self) -> None:
        self.out: list[dict] = []

    def add(self, cid: str, section: str, paper: str, criterion: str, ok: bool, measured: dict,
            reason: Callable[[], str], kind: str = "paper") -> None:
        c = {"id": cid, "section": section, "paper": paper, "kind": kind, "criterion": criterion,
             "measured": measured, "pass": bool(ok)}
        if not ok:
            c["reason"] = reason()
        self.out.append(c)


def count(claim_list: list[dict]) -> dict[str, tuple[int, int]]:
    """kind -> (passed, total)."""
    out: dict[str, tuple[int, int]] = {}
    for c in claim_list:
        p, n = out.get(c["kind"], (0, 0))
        out[c["kind"]] = (p + c["pass"], n + 1)
    return out


def claims(r: dict[str, dict], groups: dict, extra: dict[str, dict]) -> list[dict]:
    """Every claim: the paper's in its order, then this project's interpretations."""
    c = _Claims()
    _posture(c, r)
    _rising(c, r, extra)
    _arm_forces(c, r)
    _pdmr_buckle(c, r, extra)
    _integrator(c, r, extra)
    _robustness(c, r, groups)
    _other_and_open_loop(c, r)
    _interpretations(c, r, extra)
    return c.out


def _posture(c: _Claims, r: dict) -> None:
    none, ch, pd = r["none"], r["chrelms"], r["pdmr"]
    c.add("arm_only_knee_flexed", "IV, Fig. 5",
          "Notice that standing with the knee fully extended is not achieved.",
          f"arm only stands up and ends with the knee flexed > {ALIGNED_DEG:g} deg",
          none["stood_up"] and none["final_angles_deg"]["knee"] > ALIGNED_DEG,
          {"stood_up": none["stood_up"], "final_knee_deg": none["final_angles_deg"]["knee"]},
          lambda: f"arm only ends with the knee at {none['final_angles_deg']['knee']:.1f} deg"
                  + ("" if none["stood_up"] else " and does not stand up"))
    c.add("chrelms_knee_extended", "IV-A", "During standing only the knee joint is fully extended.",
          f"CHRELMS stands with the knee within {FULLY_EXTENDED_DEG:g} deg of full extension",
          ch["stood_up"] and ch["final_angles_deg"]["knee"] <= FULLY_EXTENDED_DEG,
          {"final_angles_deg": ch["final_angles_deg"], "stood_up": ch["stood_up"]},
          lambda: (f"CHRELMS ends with the knee at {ch['final_angles_deg']['knee']:.1f} deg"
                   + ("" if ch["stood_up"] else " and does not stand up")))
    c.add("pdmr_aligned", "IV-B",
          "In the PDMR strategy standing is achieved with the hip, knee, and ankle joints approximately aligned.",
          f"PDMR stands with |ankle|, |knee|, |hip| <= {ALIGNED_DEG:g} deg", _aligned(pd),
          {"final_angles_deg": pd["final_angles_deg"]},
          lambda: "PDMR ends at " + ", ".join(f"{k} {v:.1f} deg" for k, v in pd["final_angles_deg"].items()))
    for name, m, section, quote in (
            ("chrelms", ch, "IV-A", "During late rising phase and standing, this value quickly increases to 100%"),
            ("pdmr", pd, "IV-B", "During standing this value increases to 100%.")):
        c.add(f"{name}_legs_carry_standing", section, quote,
              f"{name.upper()}: legs carry >= {LEGS_FULL:.0%} of half body weight over the last second (vertical "
              f"ground reaction; |GRF| reported)",
              m["legs_body_weight_fraction_standing"] >= LEGS_FULL,
              {"legs_fraction_standing": m["legs_body_weight_fraction_standing"],
               "legs_grf_fraction_standing": m.get("legs_grf_fraction_standing")},
              lambda m=m, name=name: (f"{name.upper()}'s legs carry {_pct(m['legs_body_weight_fraction_standing'])}"
                                      f" of half body weight standing"))


def _early(e: dict) -> str:
    return (f"ankle range {_num(e.get('early_ankle_range_deg'), '.1f')} deg, knee extends "
            f"{_num(e.get('early_knee_extension_deg'), '.1f')} deg, hip {_num(e.get('early_hip_extension_deg'), '.1f')}"
            f" deg, rate correlation {_num(e.get('early_sync'))}")


def _rising(c: _Claims, r: dict, extra: dict) -> None:
    ch, pd = r["chrelms"], r["pdmr"]
    e = extra["chrelms"]
    ok = (e.get("early_ankle_range_deg") is not None and e["early_ankle_range_deg"] <= ANKLE_CONSTANT_DEG
          and e["early_knee_extension_deg"] >= EXTENDS_DEG and e["early_hip_extension_deg"] >= EXTENDS_DEG
          and e["early_sync"] is not None and e["early_sync"] >= SYNCHRONOUS)
    c.add("chrelms_ankle_constant_early", "IV-A",
          "With CHRELMS hip and knee joints extend synchronously while the angle of the ankle joint almost remains "
          "constant during early rising phase",
          f"CHRELMS, first half of rising (seat-off to upright): ankle range <= {ANKLE_CONSTANT_DEG:g} deg while hip "
          f"and knee each extend >= {EXTENDS_DEG:g} deg with their extension rates correlated >= {SYNCHRONOUS:g}",
          ok, {k: e.get(k) for k in ("early_ankle_range_deg", "early_knee_extension_deg", "early_hip_extension_deg",
                                      "early_sync", "early_window_s")},
          lambda: f"CHRELMS in early rising: {_early(e)}")
    early_ch, early_pd = e.get("legs_fraction_early"), extra["pdmr"].get("legs_fraction_early")
    c.add("chrelms_legs_little_early", "IV-A",
          "At the beginning of rising the legs carry only a small portion of the body weight",
          f"CHRELMS: legs carry < {SMALL_PORTION:.0%} of half body weight in the first half of rising",
          early_ch is not None and early_ch < SMALL_PORTION,
          {"legs_fraction_early": early_ch, "legs_grf_fraction_early": e.get("legs_grf_fraction_early")},
          lambda: f"CHRELMS's legs carry {_pct(early_ch)} of half body weight in the first half of rising")
    c.add("pdmr_legs_significant_early", "V",
          "During early rising phase with PDMR, the legs carry a significant portion of the body weight",
          f"PDMR: legs carry >= {SIGNIFICANT:.0%} of half body weight in the first half of rising, more than CHRELMS's",
          early_pd is not None and early_pd >= SIGNIFICANT and (early_ch is None or early_pd > early_ch),
          {"pdmr_legs_fraction_early": early_pd, "chrelms_legs_fraction_early": early_ch},
          lambda: f"PDMR's legs carry {_pct(early_pd)} in the first half of rising (CHRELMS {_pct(early_ch)})")
    t_pos, flex = e.get("knee_deficit_positive_s"), e.get("knee_flexion_after_deficit_deg")
    c.add("chrelms_knee_deficit_positive", "IV-A, Fig. 9",
          "when the knee moment deficit becomes positive at t = 1.95 s (thus, a flexion moment is generated) the knee "
          "slightly flexes",
          f"CHRELMS: the knee deficit turns positive after seat-off and the knee then re-flexes by 0.5 ... "
          f"{SLIGHT_DEG:g} deg within 0.5 s (paper: at 1.95 s)",
          t_pos is not None and flex is not None and 0.5 <= flex <= SLIGHT_DEG,
          {"knee_deficit_positive_s": t_pos, "knee_flexion_after_deg": flex, "paper_s": 1.95},
          lambda: (f"the knee deficit stays <= 0 from seat-off ({_num(ch['seat_off_s'])} s) to the end of rising "
                   f"(upright at {_num(ch['upright_reached_s'])} s)" if t_pos is None else
                   f"the knee deficit turns positive at {t_pos:.2f} s and the knee then re-flexes {flex:.1f} deg"))
    bc, bp = ch["knee_buckle_rising_deg"], pd["knee_buckle_rising_deg"]
    c.add("chrelms_reflexion_less", "IV-B",
          "A similar, although less significant effect is observed with CHRELMS",
          "CHRELMS's knee re-flexes while rising (>= 0.5 deg), less than PDMR's",
          0.5 <= bc < bp, {"chrelms_buckle_rising_deg": bc, "pdmr_buckle_rising_deg": bp,
                           "chrelms_at_s": ch["knee_buckle_rising_s"], "pdmr_at_s": pd["knee_buckle_rising_s"]},
          lambda: f"CHRELMS's knee re-flexes {bc:.1f} deg while rising, PDMR's {bp:.1f} deg")
    rising = pd["legs_body_weight_fraction_rising"]
    c.add("pdmr_legs_carry_rising", "IV-B",
          "During rising (t = 2.2 ... 3.0 s) the legs carry more than 50% of the body weight",
          "PDMR: legs carry > 50 % of half body weight from seat-off to standing (vertical; |GRF| and the paper's "
          "window reported)",
          rising is not None and rising > 0.5,
          {"legs_fraction_rising": rising, "legs_grf_fraction_rising": pd.get("legs_grf_fraction_rising"),
           "legs_fraction_paper_window": extra["pdmr"]["legs_fraction_paper_window"]},
          lambda: f"PDMR's legs carry {_pct(rising)} of half body weight from seat-off to standing")


def _arm_forces(c: _Claims, r: dict) -> None:
    none, ch, pd = r["none"], r["chrelms"], r["pdmr"]
    ratio = {s: r[s]["arm_impulse_ns"] / none["arm_impulse_ns"] for s in ("chrelms", "pdmr")}
    c.add("arm_forces_reduced", "V", "Thus, both strategies lead to a significant reduction of arm forces",
          f"CHRELMS and PDMR: arm impulse (integral of |F_y| over the run) reduced by >= {SIGNIFICANT:.0%} against arm "
          f"only's",
          all(v <= 1 - SIGNIFICANT for v in ratio.values()),
          {"arm_only_impulse_ns": none["arm_impulse_ns"],
           **{f"{s}_impulse_ns": r[s]["arm_impulse_ns"] for s in ratio}, **{f"{s}_ratio": v for s, v in ratio.items()}},
          lambda: "; ".join(f"{s.upper()}'s arm impulse is {v:.0%} of arm only's (a {1 - v:.0%} reduction)"
                            for s, v in ratio.items() if v > 1 - SIGNIFICANT))
    c.add("pdmr_reduction_higher", "IV-B",
          "The reduction of arm forces in the PDMR strategy is higher than in the CHRELMS strategy.",
          "PDMR's arm impulse is lower than CHRELMS's (standing arm forces reported)",
          pd["arm_impulse_ns"] < ch["arm_impulse_ns"],
          {"pdmr_impulse_ns": pd["arm_impulse_ns"], "chrelms_impulse_ns": ch["arm_impulse_ns"],
           "pdmr_standing_n": pd["arm_force_mean_standing_n"], "chrelms_standing_n": ch["arm_force_mean_standing_n"]},
          lambda: (f"PDMR's arm impulse is {pd['arm_impulse_ns']:.0f} N s, CHRELMS's {ch['arm_impulse_ns']:.0f} N s "
                   f"(standing {pd['arm_force_mean_standing_n']:.0f} vs {ch['arm_force_mean_standing_n']:.0f} N)"))


def _pdmr_buckle(c: _Claims, r: dict, extra: dict) -> None:
    ch, pd, f100 = r["chrelms"], r["pdmr"], r["pdmr_fmax100"]
    buckle = pd["knee_buckle_rising_deg"]
    c.add("pdmr_knee_buckles", "IV-B",
          "as soon as the knee has reached almost full extension, it suddenly buckles by about 25°",
          f"PDMR: the knee re-flexes by >= {BUCKLE_MIN_DEG:g} deg between seat-off and standing (paper ~25 deg)",
          buckle >= BUCKLE_MIN_DEG,
          {"knee_buckle_rising_deg": buckle, "at_s": pd["knee_buckle_rising_s"], "paper_deg": 25.0,
           "standing_sway_deg": pd["standing_sway_deg"]},
          lambda: (f"PDMR's knee re-flexes {buckle:.1f} deg while rising (at {_num(pd['knee_buckle_rising_s'])} s), "
                   f"{f100['knee_buckle_rising_deg']:.1f} deg at 100 % F_max; the vertical arm force falls "
                   f"{extra['pdmr']['arm_force_dip_n']:.0f} N below its running peak while rising "
                   f"(docs/STRATEGIES.md: the scan over the assumed parameters)"))
    drop = extra["pdmr"].get("ankle_dorsiflexion_after_buckle_deg")
    c.add("pdmr_ankle_dorsiflexion_after_buckle", "IV-B",
          "it suddenly buckles by about 25°, and the ankle joint goes back into the desired dorsiflexion",
          f"PDMR: from the onset of the rising re-flexion to 0.3 s after its peak the ankle moves >= "
          f"{DORSIFLEXION_DEG:g} deg towards dorsiflexion",
          drop is not None and drop >= DORSIFLEXION_DEG,
          {"ankle_towards_dorsiflexion_deg": drop, "knee_buckle_rising_deg": buckle},
          lambda: (f"PDMR's knee re-flexes {buckle:.1f} deg while rising: no onset to follow the ankle from"
                   if drop is None else
                   f"PDMR's ankle moves {drop:.1f} deg towards dorsiflexion around the {buckle:.1f}-deg re-flexion"))
    dt = (None if pd["upright_reached_s"] is None or ch["upright_reached_s"] is None
          else pd["upright_reached_s"] - ch["upright_reached_s"])
    c.add("pdmr_longer_transfer", "IV-B",
          "This increases the duration of the sit-to-stand transfer for more than one second compared to CHRELMS.",
          "PDMR reaches upright standing more than 1 s later than CHRELMS",
          dt is not None and dt > 1.0,
          {"pdmr_upright_s": pd["upright_reached_s"], "chrelms_upright_s": ch["upright_reached_s"], "difference_s": dt},
          lambda: (f"PDMR is upright at {_num(pd['upright_reached_s'])} s, CHRELMS at {_num(ch['upright_reached_s'])} "
                   f"s; PDMR's rising re-flexion ({buckle:.1f} deg) is too small to delay it"))
    c.add("pdmr_fmax100_no_buckling", "IV-B",
          "In simulations where muscle forces of a neurologically intact subject are assumed (100% maximum muscle "
          "forces, F_max, Appendix II, Table II), this effect was not observed.",
          f"PDMR at 100 % F_max: rising re-flexion < {NO_BUCKLE_DEG:g} deg and below the 45 % patient's",
          f100["knee_buckle_rising_deg"] < NO_BUCKLE_DEG and f100["knee_buckle_rising_deg"] < buckle,
          {"fmax100_buckle_rising_deg": f100["knee_buckle_rising_deg"], "fmax45_buckle_rising_deg": buckle},
          lambda: (f"at 100 % F_max the knee re-flexes {f100['knee_buckle_rising_deg']:.1f} deg while rising "
                   f"(45 %: {buckle:.1f} deg)"))


def _integrator(c: _Claims, r: dict, extra: dict) -> None:
    integ = r["chrelms_integrator"]
    ei, e1 = extra["chrelms_integrator"], extra["chrelms"]
    windup = (not integ["stood_up"]
              or ei["saturated_fraction"] >= max(WINDUP_SATURATED, 2 * e1["saturated_fraction"])
              or ei["hyperextension_deg"] >= 10.0 or ei["trunk_error_rms_deg"] >= 2 * e1["trunk_error_rms_deg"])
    keys = ("saturated_fraction", "hyperextension_deg", "trunk_error_rms_deg")
    c.add("chrelms_integrator_windup", "IV-A",
          "when we tried H(z) as an integrator, as proposed in [5] for the static case, a natural standing-up "
          "movement could not be achieved. [...] arm forces are always positive (to support the legs), and cause "
          "integrator wind up.",
          f"CHRELMS (default structure) with an integrating H(z) winds up: it does not stand, or channels saturated >= "
          f"{WINDUP_SATURATED:.0%} of the time and twice H(z) = 1's, or a joint hyperextended >= 10 deg standing, or "
          f"the trunk off its reference twice as much as H(z) = 1",
          windup, {"integrator": {k: ei[k] for k in keys}, "h1": {k: e1[k] for k in keys},
                   "stood_up": integ["stood_up"]},
          lambda: ("no wind-up: " + ", ".join(f"{k} {ei[k]:.3g} (H = 1: {e1[k]:.3g})" for k in keys)))


def _robustness(c: _Claims, r: dict, groups: dict) -> None:
    rob, none = groups["robustness"], r["none"]
    c.add("robustness_parameter_errors", "V-C",
          "in the presence of inverse dynamic parameter uncertainties the resulting standing-up movements were "
          "still satisfactory.",
          f"10-30 % inverse-model parameter errors: per level and strategy >= {SATISFACTORY_SHARE:.0%} of the runs stand "
          f"with knee <= 10 deg, |hip|, |ankle| <= 15 deg (stood-up and aligned shares reported)",
          all(v["aligned_rate"] >= SATISFACTORY_SHARE for v in rob.values()),
          {k: {"stood_up": v["success_rate"], "standing_ok": v["aligned_rate"]} for k, v in rob.items()},
          lambda: "; ".join(f"{k}: {v['aligned_rate']:.0%} stand so ({v['success_rate']:.0%} stand up)"
                            for k, v in rob.items() if v["aligned_rate"] < SATISFACTORY_SHARE))
    kept = {}
    for s in ("pdmr", "chrelms"):
        nominal = 1 - r[s]["arm_impulse_ns"] / none["arm_impulse_ns"]
        for level in ("10pct", "20pct", "30pct"):
            err = 1 - rob[f"{s}_{level}"]["arm_impulse_ns"] / none["arm_impulse_ns"]
            kept[f"{s}_{level}"] = {"reduction": err, "nominal_reduction": nominal,
                                    "kept_of_nominal": err / nominal if nominal > 0 else None}
    worst = {s: kept[f"{s}_30pct"] for s in ("pdmr", "chrelms")}

    def ok(k: dict) -> bool:
        return k["reduction"] >= SIGNIFICANT and k["kept_of_nominal"] is not None and k["kept_of_nominal"] < 1.0
    c.add("robustness_less_effective", "V-C", "Reduction of upper body effort was significant although less effective",
          f"at 30 % error, for both strategies: the mean arm-impulse reduction against arm only is >= {SIGNIFICANT:.0%} "
          f"(significant) and below the nominal run's (less effective)",
          all(ok(k) for k in worst.values()), kept,
          lambda: "; ".join(f"{s}: reduction {k['reduction']:.0%} at 30 % error against {k['nominal_reduction']:.0%} "
                            f"nominal" for s, k in worst.items() if not ok(k)))
    noi = groups["noise"]
    judged = {}
    for s, (key, factor) in NOISE_MEASURES.items():
        top = noi[s][-1]
        judged[s] = {"measure": key, "noise_free": r[s][key], "top_level": top[key], "factor": factor,
                     "success_rate": top["success_rate"],
                     "other": {k: (r[s][k], top[k]) for k in ("arm_force_mean_standing_n", "joint_accel_rms_deg_s2")
                               if k != key}}

    def degraded(s: str) -> bool:
        j = judged[s]
        return j["success_rate"] < 1.0 or j["top_level"] >= j["factor"] * j["noise_free"]
    c.add("noise_degrades_quality", "V-C", "Whereas poor sensory signals strongly decrease the quality of the movements",
          "at the highest noise level (rates by plain backward difference of the noisy angles), per strategy on the "
          "measure its input carries the noise into: a run fails, or PDMR's standing arm force doubles, or CHRELMS's "
          "joint-acceleration RMS rises by half (the other measure reported)",
          all(degraded(s) for s in judged),
          {"judged": judged, "top_level_with_rate_low_pass": groups.get("noise_filtered")},
          lambda: "; ".join(f"{s}: {judged[s]['measure']} {judged[s]['noise_free']:.0f} -> "
                            f"{judged[s]['top_level']:.0f}" for s in judged if not degraded(s)))


def _other_and_open_loop(c: _Claims, r: dict) -> None:
    other = {s: (r[f"other_{s}"], r[s]) for s in ("chrelms", "pdmr")}
    c.add("other_individual_similar", "V-C",
          "In comparison to the previous simulation runs the resulting standing-up movements did not change "
          "significantly.",
          "another individual stands up with both strategies; final knee within 5 deg and standing leg load within "
          "10 points of the paper's patient",
          all(o["stood_up"] and abs(o["final_angles_deg"]["knee"] - n["final_angles_deg"]["knee"]) <= 5.0
              and abs(o["legs_body_weight_fraction_standing"] - n["legs_body_weight_fraction_standing"]) <= 0.10
              for o, n in other.values()),
          {s: {"stood_up": o["stood_up"], "final_knee_deg": o["final_angles_deg"]["knee"],
               "nominal_final_knee_deg": n["final_angles_deg"]["knee"],
               "legs_standing": o["legs_body_weight_fraction_standing"],
               "nominal_legs_standing": n["legs_body_weight_fraction_standing"]} for s, (o, n) in other.items()},
          lambda: "; ".join(f"{s}: {'stands' if o['stood_up'] else 'does not stand'}, knee "
                            f"{o['final_angles_deg']['knee']:.1f} deg (nominal {n['final_angles_deg']['knee']:.1f}), "
                            f"legs {_pct(o['legs_body_weight_fraction_standing'])} (nominal "
                            f"{_pct(n['legs_body_weight_fraction_standing'])})" for s, (o, n) in other.items()))
    ol = r["open_loop"]
    keys = ("arm_impulse_ns", "arm_force_mean_standing_n", "cop_outside_after_seat_off_s", "com_behind_heel_max_m")

    def misses(m: dict) -> list[str]:
        out = [] if m["arm_impulse_ns"] <= (1 - SIGNIFICANT) * ol["arm_impulse_ns"] else [keys[0]]
        return out + [k for k in keys[1:] if (m.get(k) or 0.0) > (ol.get(k) or 0.0)]
    ch, pd = r["chrelms"], r["pdmr"]
    c.add("closed_loop_beats_open_loop", "V",
          "Both strategies significantly improve movements as compared to standing up without FES-support (arm "
          "support only, Fig. 5) or open-loop FES-support",
          f"CHRELMS and PDMR against open loop: arm impulse >= {SIGNIFICANT:.0%} lower, and standing arm force, COP "
          f"outside the foot after seat-off and COM behind the heel no larger",
          not misses(ch) and not misses(pd),
          {s: {k: m.get(k) for k in keys} for s, m in (("open_loop", ol), ("chrelms", ch), ("pdmr", pd))},
          lambda: "; ".join(f"{s}: " + ", ".join(f"{k} {m.get(k) or 0:.3g} (open loop {ol.get(k) or 0:.3g})"
                                                for k in misses(m))
                            for s, m in (("chrelms", ch), ("pdmr", pd)) if misses(m)))


def _interpretations(c: _Claims, r: dict, extra: dict) -> None:
    none = r["none"]
    for name in ("chrelms", "pdmr"):
        m = r[name]
        peak = m["arm_force_peak_n"] / none["arm_force_peak_n"]
        circular = " (circular: the pose sweep chose the reference partly to meet it)" if name == "pdmr" else ""
        c.add(f"{name}_peak_arm_force", "Abstract", "Arm forces can be significantly reduced.",
              f"{name.upper()}: peak vertical arm force <= {PEAK_BELOW:.0%} of arm only's (the paper gives no "
              f"number){circular}",
              peak <= PEAK_BELOW, {"peak_n": m["arm_force_peak_n"], "arm_only_peak_n": none["arm_force_peak_n"],
                           "ratio": peak, "peak_at_s": extra[name].get("peak_force_s")},
              lambda name=name, m=m, peak=peak: (
                  f"{name.upper()}'s peak is {m['arm_force_peak_n']:.0f} N ({peak:.0%} of arm only's) at "
                  f"t = {extra[name]['peak_force_s']:.2f} s, seat-off at {_num(m['seat_off_s'])} s"),
              kind="interpretation")
