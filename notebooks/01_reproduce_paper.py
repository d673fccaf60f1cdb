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
# # Reproducing the paper: Table II, the figures and the replay
#
# Ferrara, Incremona, Sangiovanni, *Integral Sliding Mode Based Switched Structure Control
# Scheme for Robot Manipulators*, Section V, on the bundled COMAU SMART3-S2. This notebook runs
# the comparison of the switched scheme (Sw) with the decentralized (Dec) and centralized (Cen)
# loops, prints Table II beside the paper's, draws Figs. 2-4 and replays the switched run.
#
# The paper's horizon is 10 s (`HORIZON_S`); the test suite runs this notebook on a short
# horizon by setting `ISM_NOTEBOOK_HORIZON`, so its numbers are only meaningful at 10 s.

# %% tags=["parameters"]
# %matplotlib inline
import os

HORIZON_S = float(os.environ.get("ISM_NOTEBOOK_HORIZON", "10.0"))
SEED = 0

# %%
from ism_robot import Scenario
from ism_robot.comparison import format_comparison, run_comparison

scenario = Scenario().replace(horizon_s=HORIZON_S, seed=SEED)
report = run_comparison(scenario, keep_results=True)
results = report.pop("results")
print(format_comparison(report))

# %% [markdown]
# ## Why the numbers differ from the paper's
#
# The paper does not publish its noise, model mismatch, filter constant μ, horizon, or how it
# handled the initial error; exact agreement is not expected. The large differences have
# causes one can see in the runs below:
#
# - **τ_RMS** is dominated by the first milliseconds: the Mode-1 PD meets the initial error
#   π/15 with about 4.6·10⁵ N·m (the paper reports no saturation, and neither does our default).
#   After that, the Mode-1 sign law alone switches ±K_j B̄_j / Kr_j = ±424, ±109, ±8 N·m at the
#   sample rate, which puts joint 1's Mode-1 τ_RMS above the paper's 253 N·m whatever else
#   happens.
# - **h_dec,RMS** includes the gravity load Kr B̄⁻¹ g(q), hundreds of rad/s² on this model even at
#   rest: the paper's smaller values cannot hold the identified arm against gravity.
# - **e_RMS** of joint 1 is the initial error decaying at the nominal PD's slow pole; same order
#   and ranking as the paper (Dec < Sw < Cen).
# - The scenario is the paper's model as printed: viscous friction only (its Section II leaves
#   static friction out), Table I's gains exactly. The unpublished settings (noise, friction
#   mismatch, μ, dwell, index window) are fitted to Table II by the campaign
#   `examples/fit_table_ii.toml`; `compare` prints every entry's ratio to the paper's, and the
#   reason computed from the run for each entry beyond 3x. The Mode-1 switching index discounts
#   the static gravity load, without which the rule toggles every dwell period (notebook 02).
# - Sw's first switch, at the end of the dwell, is the initial-error transient (the reaching
#   phase: the estimate is saturated near ±K and reads far from the true h), not a measured
#   demand; the return to Mode 1 comes when joint 3 has arrived. The README's deviation table
#   gives every value and its source.

# %%
summary = {label: report["strategies"][label] for label in results}
for label, entry in summary.items():
    print(f"{label}: switches at {[round(t, 3) for t in entry['switch_times_s']]} s, "
          f"tau_RMS after 10 ms = {[round(j['tau_rms_after_10ms'], 1) for j in entry['joints']]} N m")

# %% [markdown]
# ## Fig. 2: tool path, switching index, torques, mode flag

# %%
from ism_robot.viz import figures

figures.fig2_overview(results["Sw"])

# %% [markdown]
# ## Fig. 3: the sliding variables (Σ = 0 at each switch, sliding kept across)

# %%
figures.fig3_sliding(results["Sw"])

# %% [markdown]
# ## Fig. 4: joints, velocities, accelerations and their errors

# %%
figures.fig4_joints(results["Sw"])

# %% [markdown]
# ## Sw, Dec and Cen side by side, and the estimator against the truth (a figure the paper lacks)

# %%
figures.comparison(results)

# %%
figures.estimator(results["Sw"])

# %% [markdown]
# ## Replay
#
# The switched run in the browser: the arm from the URDF's visual geometry, the reference tool
# path (blue) and the actual one (red). The page is self-contained (an iframe `srcdoc`), so it
# also works on a remote kernel. `ism-robot replay run.npz --html replay.html` writes the same
# page to a file.

# %%
from ism_robot.viz.replay import ReplayOptions, inline

inline(results["Sw"], ReplayOptions(speed=1.0))
