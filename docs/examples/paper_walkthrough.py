# %% [markdown]
# # The RV-M1 paper scenario from Python
#
# A jupytext-style script (open it in Jupyter with jupytext, where the figures show
# inline, or run it as `python docs/examples/paper_walkthrough.py`): load a parameter
# set, run the paper's comparison, plot the joint errors, write the 3D replay and the
# browser report, and export the arm as URDF and MJCF. It needs only an installed rvm1
# (the paper scenario ships in the package). Everything is written under `walkthrough/`
# in the current folder.

# %%
from pathlib import Path

import numpy as np

import rvm1
from rvm1 import dynamics

out = Path("walkthrough")
out.mkdir(exist_ok=True)
robot = rvm1.load("cad")            # or rvm1.load("my_arm.toml")
q = np.radians([0, 60, -80, 20, 0])
print(f"{robot.name}: link masses {robot.masses} kg")
print("gravity torque at q [N·m]:", np.round(dynamics.gravity(robot, q), 4))

# %% [markdown]
# ## Run the paper scenario (PD + gravity compensation on the cad and solid plants)

# %%
from importlib.resources import as_file, files

from rvm1.scenarios import run
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.reports.results import write_results

with as_file(files("rvm1.scenarios") / "paper.toml") as paper:   # shipped in the package
    scenario = load_scenario(paper)
results = [run(spec) for spec in scenario.runs]      # the native plant FMU, 0.1 ms steps
for r in results:
    print(f"{r.name}: {r.status}, RMS joint error {r.metrics['rms_joint_error'] * 1e3:.2f} mrad")
files_written = write_results(results, out / "paper", title=scenario.title,
                              source=str(scenario.path))
results[1]                      # a run in short

# %% [markdown]
# ## Plot the joint errors (cf. paper Fig. 12)

# %%
import matplotlib.pyplot as plt     # inline in a notebook; a file either way

axes = results[0].plot(["q", "e"])    # one run: angles (reference dashed) and errors
axes[0].figure.savefig(out / "cad_run.png", dpi=100)

fig, ax = plt.subplots(figsize=(7, 3))
for r in results:
    for i in (2, 3, 4):
        ax.plot(r.time, np.degrees(r.signals[f"e[{i}]"]), label=f"{r.name} e{i}")
ax.set_xlabel("time [s]")
ax.set_ylabel("joint error [deg]")
ax.legend(ncol=2, fontsize=8)
fig.tight_layout()
fig.savefig(out / "joint_errors.png", dpi=100)

# %% [markdown]
# ## Animate: the 3D replay (GIF) and the browser report (index.html)

# %%
from rvm1.scenarios.reports.page import write_views

views = write_views(out / "paper")
print("replay:", views["animation"], " report:", views["page"], *views["notes"])

# %% [markdown]
# ## Export the arm for Pinocchio, MuJoCo, ROS tools ...

# %%
from rvm1.robot_description import to_mjcf, to_urdf

(out / "rvm1_cad.urdf").write_text(to_urdf(robot), encoding="utf-8")
(out / "rvm1_cad.xml").write_text(to_mjcf(robot), encoding="utf-8")
with_payload = robot.replace(payload=0.3)       # a 0.3 kg point mass at the tool point
(out / "rvm1_cad_payload.urdf").write_text(to_urdf(with_payload), encoding="utf-8")
print("wrote", *sorted(p.name for p in out.glob("rvm1_cad*")))
