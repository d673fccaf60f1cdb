# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # How the switching block decides, and how well the ISM estimates the perturbation
#
# The switching block reads the active loop's perturbation estimate ĥ = −ũ (the low-pass
# filtered sign law), computes an index and compares it with the active mode's threshold:
# Mode 1 → Mode 2 when p_sw(ĥ_dec) > T_max, Mode 2 → Mode 1 when p_sw(ĥ_cen) < A_min. A fresh
# filter reads ĥ ≈ 0, so a dwell time holds the rule back after each switch.
#
# As in notebook 01, `HORIZON_S` is the paper's 10 s; the tests set a short one.

# %% tags=["parameters"]
# %matplotlib inline
import os

HORIZON_S = float(os.environ.get("ISM_NOTEBOOK_HORIZON", "10.0"))

# %%
import numpy as np
from IPython.display import Markdown, display

from dataclasses import dataclass

from ism_robot import Result, Scenario, build, config, simulate, summarize
from ism_robot.checks import judge
from ism_robot.metrics import Metrics

base = Scenario().replace(horizon_s=HORIZON_S)


@dataclass(frozen=True)
class Run:
    """A switched run: its metrics, how many of its switches toggled (its checks), the result itself."""

    metrics: Metrics
    toggles: int
    result: Result


def switched(changes: dict) -> Run:
    """Run the switched scheme with some scenario keys changed."""
    scenario = config.from_dict(changes, base=base)
    result = simulate(build(scenario), "sw")
    metrics = summarize(result)
    return Run(metrics, judge(metrics, result.scenario).toggles, result)


def describe(label: str, run: Run) -> str:
    """One line: the switches, how many were toggles, the Mode-1 share."""
    times = run.metrics.switch_times_s
    shown = ", ".join(f"{t:.3f}" for t in times[:6]) + (" ..." if len(times) > 6 else "")
    line = (f"{label:30} {len(times):3d} switches ({run.toggles} at the first chance the dwell allowed) "
            f"[{shown}]  Mode 1 share {100 * run.metrics.mode1_share:5.1f} %")
    print(line)
    return line


def percent(value) -> str:
    return "-" if value is None else f"{100 * value:.2f} %"


# %% [markdown]
# ## The index: the paper's plain RMS against the gravity-discounted one
#
# With the paper's plain RMS of ĥ_dec, gravity keeps the Mode-1 index high even at rest.
# Subtracting the static load that the model's gravity explains, Kr B̄⁻¹ ĝ(q), leaves what
# moving asks of the loop. The cell after the runs says what they show.

# %%
import pinocchio as pin

from ism_robot.analysis.model import mode1_torque_gain

setup = build(base)
model = setup.controller_model
at_rest = mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia) * pin.computeGeneralizedGravity(
    model, model.createData(), np.asarray(base.reference.q_end))
default, plain = switched({}), switched({"switching": {"mode1_index": "rms"}})
describe("default (rms_minus_gravity)", default)
describe("paper's plain RMS", plain)

# %%
t_max = base.switching.t_max
display(Markdown(
    f"At the final pose the gravity load alone is Kr B̄⁻¹ g(q) = {', '.join(f'{x:.0f}' for x in at_rest)} rad/s² "
    f"(RMS {np.sqrt(np.mean(at_rest ** 2)):.0f}), against T_max = {t_max:g}. With the plain RMS the scheme switches "
    f"{len(plain.metrics.switch_times_s)} times, {plain.toggles} of them at the first decision the dwell allowed "
    f"(toggling); with gravity discounted, {len(default.metrics.switch_times_s)} times, {default.toggles} toggling."
    + ("" if HORIZON_S >= 7 else f" (This run's horizon, {HORIZON_S:g} s, ends before the motion does, at 6.7 s: "
                                 "the paper's 10 s shows the whole story.)")))

# %% [markdown]
# ## Thresholds
#
# A_min decides *when* the scheme returns to Mode 1; T_max whether what Mode 1 then measures
# counts as demanding. The cell after the runs reads Mode 1's index off the default run, at the
# first decision after the return (one dwell after it) and over the settled cruise, and sets it
# against each T_max.

# %%
for a_min in (0.03, 0.08, 0.3):
    describe(f"A_min = {a_min}", switched({"switching": {"a_min": a_min}}))
by_t_max = {t: switched({"switching": {"t_max": t}}) for t in (100.0, 150.0, 400.0)}
for t, run in by_t_max.items():
    describe(f"T_max = {t:g}", run)

# %%
result = default.result
t, p, flag = result["t"], result["p_sw"], result["mode_flag"]
dwell = base.switching.dwell_s
returns = [s for s in result.facts["switch_times_s"] if flag[min(int(round(s / result.sample_time)), len(t) - 1)] == 1]
if returns:
    back = returns[0]
    at_decision = float(np.interp(back + dwell, t, p))
    cruise = (t > back + 5 * dwell) & (t < min(base.reference.t_end[:2])) & (flag == 1)
    cruise_text = (f"over the settled cruise of joints 1-2 (from five dwells after the return to "
                   f"{min(base.reference.t_end[:2]):g} s) it reads {np.nanmin(p[cruise]):.0f}-{np.nanmax(p[cruise]):.0f}"
                   if cruise.any() else "this run ends before the cruise settles")
    lines = [f"The default run returns to Mode 1 at {back:.3f} s. Right after a switch the index is the fresh "
             f"estimator's transient: one dwell later, at the first decision the rule may take, it reads "
             f"{at_decision:.0f}; {cruise_text}."]
    for t_max_value, run in by_t_max.items():
        verdict = "above" if at_decision > t_max_value else "below"
        lines.append(f"- T_max = {t_max_value:g}: the index at that first decision is {verdict} it, and the run "
                     f"switches {len(run.metrics.switch_times_s)} times, {run.toggles} of them toggling.")
    text = "\n".join(lines)
else:
    text = (f"The default run does not return to Mode 1 within {HORIZON_S:g} s, so this horizon says nothing about "
            "the index back in Mode 1; the paper's 10 s does.")
display(Markdown(text))

# %% [markdown]
# ## Dwell time
#
# A dwell time shorter than a few μ lets the rule read a filter that has not settled.

# %%
for dwell_s in (0.005, 0.05, 0.2):
    describe(f"dwell = {1e3 * dwell_s:g} ms", switched({"switching": {"dwell_s": dwell_s}}))

# %% [markdown]
# ## The estimator against the truth, and what μ does
#
# The simulator knows the true perturbation h (from the plant). The estimator error is measured
# against h passed through the same first-order filter (what the filter can see), skipping 5 μ
# after t0 and after each switch; "-" is a mode the run did not use long enough to judge. A
# small μ follows h closely but lets the switching ripple through (≈ 2 sup|Σ| / μ); a large μ
# smooths but lags (≈ μ sup|dh/dt|). The dwell time scales with μ here (5 μ) so that the rule
# always reads a settled filter.

# %%
by_mu = {}
for mu in (0.002, 0.01, 0.05):
    m = by_mu[mu] = switched({"mode1": {"mu_s": mu}, "mode2": {"mu_s": mu}, "switching": {"dwell_s": 5 * mu}}).metrics
    err, raw = m.estimator_rel_error, m.estimator_rel_error_raw
    print(f"mu = {1e3 * mu:4.0f} ms: error vs filtered h: mode 1 {percent(err['mode1'])}, mode 2 {percent(err['mode2'])}; "
          f"vs raw h: mode 1 {percent(raw['mode1'])}, mode 2 {percent(raw['mode2'])}; "
          f"{len(m.switch_times_s)} switches")

# %%
judged = {mu: m.estimator_rel_error["mode2"] for mu, m in by_mu.items() if m.estimator_rel_error["mode2"]}
raw2 = {mu: m.estimator_rel_error_raw["mode2"] for mu, m in by_mu.items() if m.estimator_rel_error_raw["mode2"]}
if judged and raw2:
    best = min(judged, key=judged.get)
    display(Markdown(
        f"Against the filtered h (what the filter can follow), Mode 2's estimate is closest with μ = "
        f"{1e3 * best:g} ms ({percent(judged[best])}); against the raw h it reads "
        + ", ".join(f"{percent(raw2[mu])} at {1e3 * mu:g} ms" for mu in sorted(raw2))
        + (f" (no Mode 2 to judge at {', '.join(f'{1e3 * mu:g} ms' for mu in sorted(set(by_mu) - set(raw2)))}: "
           "that run never switched to it long enough)" if set(by_mu) - set(raw2) else "") + "."))
else:
    display(Markdown(f"In {HORIZON_S:g} s no run stays in Mode 2 past the five μ the judgement skips: nothing to "
                     "judge here (the paper's 10 s has it)."))

# %%
from ism_robot.viz import figures

figures.estimator(result)

# %%
figures.fig2_overview(result)

# %% [markdown]
# ## A strategy of your own
#
# A strategy is a small class registered by name (the plug-in guide in the documentation has
# the rest). Running this cell again replaces the class it registered: a notebook cell may be
# re-run.

# %%
from ism_robot.control import DecentralizedISM, register


@register
class StiffDec(DecentralizedISM):
    """Mode 1 with twice the sliding gain."""

    name = "stiffdec"

    @classmethod
    def from_setup(cls, setup):
        base_loop = DecentralizedISM.from_setup(setup)
        ism = type(base_loop.ism).from_gains(kp=base_loop.ism.nominal.kp, kd=base_loop.ism.nominal.kd,
                                             K=2 * base_loop.ism.law.K, m=1.0, mu=0.01, dt=setup.dt)
        return cls(ism, gear_ratio=base_loop.gear_ratio, nominal_inertia=base_loop.nominal_inertia)


stiff = summarize(simulate(build(base), "stiffdec"))
dec = summarize(simulate(build(base), "dec"))
tv_dec, tv_stiff = dec.tau_total_variation_per_s[0], stiff.tau_total_variation_per_s[0]
print(f"chattering of joint 1, TV(tau_1) per s: Dec {tv_dec:.3g}, StiffDec {tv_stiff:.3g} N m/s: twice the gain "
      f"{'raises' if tv_stiff > tv_dec else 'does not raise'} it ({tv_stiff / tv_dec:.2f}x)")
