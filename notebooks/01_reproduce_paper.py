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
from ism_robot.comparison import format_comparison, metrics_of, run_comparison

scenario = Scenario().replace(horizon_s=HORIZON_S, seed=SEED)
report = run_comparison(scenario, keep_results=True)
results = report.pop("results")
print(format_comparison(report))

# %% [markdown]
# ## Why the numbers differ from the paper's
#
# The paper does not publish its noise, model mismatch, filter constant μ, horizon, or how it
# handled the initial error; exact agreement is not expected. The next cell computes, from this
# run and its model, the causes of the largest differences and writes them out (every number in
# it comes from the run above, so it holds at any horizon).

# %%
import numpy as np
from IPython.display import Markdown, display

from ism_robot import build
from ism_robot.explain import gravity_share, switching_amplitude

setup = build(scenario)
sign_law_torque = switching_amplitude(setup)  # B-bar_j K_j / Kr_j: what Mode 1's sign law switches by
gravity = gravity_share(setup, results["Sw"]["q"])  # RMS of Kr B-bar^-1 g(q) along the run
sw = metrics_of(report)["Sw"]  # the report is JSON: its entries read back as Metrics records
entries = {(e["label"], e["joint"], e["column"]): e for e in report["table_ii_entries"]}
below = [j for j in (1, 2, 3) if entries[("Sw", j, "h_dec_rms")]["paper"] < gravity[j - 1]]
switches = sw.switch_times_s
first_in_reaching = bool(switches) and switches[0] <= scenario.checks.reaching_s
joint3_arrives = scenario.reference.t_end[2]
tau1 = entries[("Sw", 1, "tau_rms")]
counts = report["table_ii_counts"]
display(Markdown("\n".join([
    f"- **τ_RMS of joint 1** is dominated by the first samples: the Mode-1 PD meets the initial error "
    f"π/15 with a peak of {sw.peak_abs_tau[0]:.3g} N·m (the paper reports no saturation, and neither does "
    f"our default). Our τ_RMS of joint 1 for Sw is {tau1['ours']:.4g} N·m against the paper's {tau1['paper']:.4g} "
    f"({tau1['ratio']:.3g}x: {tau1.get('reason', {}).get('text', 'within 3x, no reason needed')}). "
    f"After that, Mode 1's sign law alone switches ±K_j B̄_j / Kr_j = "
    + ", ".join(f"±{x:.0f}" for x in sign_law_torque) + " N·m at every sample while it slides.",
    f"- **h_dec,RMS** includes the gravity load Kr B̄⁻¹ g(q), whose RMS along this run is "
    + ", ".join(f"{x:.0f}" for x in gravity) + " rad/s² on joints 1-3, against the paper's h_dec,RMS of Sw "
    + ", ".join(f"{entries[('Sw', j, 'h_dec_rms')]['paper']:.4g}" for j in (1, 2, 3))
    + " rad/s²"
    + (": on joint(s) " + ", ".join(str(j) for j in below) + " the paper's value is below the gravity load alone, "
       "which no run that holds the identified arm can reach." if below else ": none below the gravity load."),
    f"- Over the whole table: {counts['within_2x']} of {counts['entries']} entries within 2x, "
    f"{counts['within_3x']} within 3x, {counts['within_10x']} within 10x; distance "
    f"{report['table_ii_distance']:.3f} (mean |log10(ours / paper)|; 0.301 is a factor 2).",
    f"- Sw switched {len(switches)} time(s)"
    + (f", first at {switches[0]:.3f} s (the dwell is {1e3 * scenario.switching.dwell_s:.3g} ms)" if switches else "")
    + (f", within the reaching phase (up to {scenario.checks.reaching_s:g} s), when the initial-error transient "
       "pins the estimate near ±K: that switch answers the transient, not a demand the estimator measured"
       if first_in_reaching else "")
    + (f"; it returned to Mode 1 at {switches[1]:.3f} s, "
       + ("after" if switches[1] >= joint3_arrives else "before") + f" joint 3's reference arrived ({joint3_arrives:g} s)"
       if len(switches) > 1 else "")
    + f". Mode 1 share {100 * sw.mode1_share:.1f} %.",
])))

# %% [markdown]
# The scenario is the paper's model as printed: viscous friction only (its Section II leaves
# static friction out), Table I's gains exactly. The unpublished settings (noise, friction
# mismatch, μ, dwell, index window) are fitted to Table II by the campaign
# `examples/fit_table_ii.toml`. The Mode-1 switching index discounts the static gravity load,
# without which the rule toggles (notebook 02 shows it).

# %%
summary = {label: m for label, m in metrics_of(report).items() if label in results}
for label, entry in summary.items():
    after = ", ".join("-" if j.tau_rms_after_10ms is None else f"{j.tau_rms_after_10ms:.1f}" for j in entry.joints)
    switches = ", ".join(f"{t:.3f}" for t in entry.switch_times_s) or "none"
    print(f"{label}: switches at [{switches}] s, tau_RMS after 10 ms = [{after}] N m")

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
# The switched run in the browser: the arm from the URDF's visual geometry, coloured by the
# active mode, and the tool paths in the colours the next cell reads from the replay's own
# settings. The page is self-contained (an iframe `srcdoc`), so it also works on a remote
# kernel. `ism-robot replay run.npz --html replay.html` writes the same page to a file.

# %%
import matplotlib.colors as mcolors

from ism_robot.viz import replay


def colour_name(rgb: int) -> str:
    """What a reader calls a 0xRRGGBB colour: grey if it has little colour, else by its hue."""
    hue, saturation, value = mcolors.rgb_to_hsv(np.array([(rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255]) / 255)
    if saturation < 0.2 or value < 0.15:
        return "grey" if value >= 0.15 else "black"
    bands = ((15, "red"), (45, "orange"), (70, "yellow"), (170, "green"), (255, "blue"), (330, "purple"), (360, "red"))
    return next(name for limit, name in bands if 360 * hue < limit)


display(Markdown(f"Tool paths: the reference is the wide **{colour_name(replay.REFERENCE_COLOUR)}** tube, the "
                 f"actual path the thin **{colour_name(replay.ACTUAL_COLOUR)}** one; links "
                 f"**{colour_name(replay.MODE_COLOURS[1])}** in Mode 1, **{colour_name(replay.MODE_COLOURS[-1])}** "
                 "in Mode 2."))
replay.inline(results["Sw"], replay.ReplayOptions(speed=1.0))
