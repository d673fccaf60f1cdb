# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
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
from ism_robot import Scenario, build, config, simulate, summarize

base = Scenario().replace(horizon_s=HORIZON_S)


def switched(changes: dict) -> dict:
    """Run the switched scheme with some scenario keys changed; its metrics."""
    scenario = config.from_dict(changes, base=base)
    return summarize(simulate(build(scenario), "sw"))


def describe(label: str, metrics: dict) -> None:
    times = metrics["switch_times_s"]
    shown = ", ".join(f"{t:.3f}" for t in times[:6]) + (" ..." if len(times) > 6 else "")
    print(f"{label:38} {len(times):3d} switches [{shown}]  Mode 1 share {100 * metrics['mode1_share']:5.1f} %")


# %% [markdown]
# ## The index: the paper's plain RMS against the gravity-discounted one
#
# With the paper's plain RMS of ĥ_dec, gravity keeps the Mode-1 index in the hundreds even at
# rest (Kr B̄⁻¹ g(q) at the final pose: 209, 400, 388 rad/s², RMS 343), above T_max = 150: after each return to Mode 1 the rule fires again as soon as the dwell
# allows, and the scheme toggles. Subtracting the static load that the model's gravity
# explains, Kr B̄⁻¹ ĝ(q), leaves what moving asks of the loop.

# %%
describe("default (rms_minus_gravity)", switched({}))
describe("paper's plain RMS", switched({"switching": {"mode1_index": "rms"}}))

# %% [markdown]
# ## Thresholds
#
# In Mode 2 the index is 0.65-0.99 while joint 3 moves and falls to 0.08 as it stops: A_min
# decides *when* the scheme returns to Mode 1. T_max decides whether the cruise of joints 1-2
# (index 16-41 in Mode 1, gravity discounted) counts as demanding.

# %%
for a_min in (0.03, 0.08, 0.3):
    describe(f"A_min = {a_min}", switched({"switching": {"a_min": a_min}}))
for t_max in (100.0, 150.0, 400.0):
    describe(f"T_max = {t_max}", switched({"switching": {"t_max": t_max}}))

# %% [markdown]
# ## Dwell time
#
# A dwell time shorter than a few μ lets the rule read a filter that has not settled.

# %%
for dwell in (0.005, 0.05, 0.2):
    describe(f"dwell = {dwell} s", switched({"switching": {"dwell_s": dwell}}))

# %% [markdown]
# ## The estimator against the truth, and what μ does
#
# The simulator knows the true perturbation h (from the plant). The estimator error is measured
# against h passed through the same first-order filter (what the filter can see), skipping 5 μ
# after t0 and after each switch. A small μ follows h closely but lets the switching ripple
# through (≈ 2 sup|Σ| / μ); a large μ smooths but lags (≈ μ sup|dh/dt|). The dwell time scales with μ
# here (5 μ) so that the rule always reads a settled filter.

# %%
for mu in (0.002, 0.01, 0.05):
    changes = {"mode1": {"mu_s": mu}, "mode2": {"mu_s": mu}, "switching": {"dwell_s": 5 * mu}}
    m = switched(changes)
    err = m["estimator_rel_error"]
    raw = m["estimator_rel_error_raw"]
    print(f"mu = {1e3 * mu:4.0f} ms: error vs filtered h  mode1 {err['mode1']}, mode2 {err['mode2']}; "
          f"vs raw h  mode1 {raw['mode1']}, mode2 {raw['mode2']}; switches {len(m['switch_times_s'])}")

# %%
from ism_robot.viz import figures

result = simulate(build(base), "sw")
figures.estimator(result)

# %%
figures.fig2_overview(result)
