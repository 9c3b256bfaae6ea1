"""The fact table the Walker test holds the generated models to, from the original release.

    python -m venv /tmp/mj233 && /tmp/mj233/bin/pip install mujoco==2.3.3 numpy
    /tmp/mj233/bin/python experiments/walker_facts.py ../shared/reference/original-walkers

The release's XML files use global coordinates, which MuJoCo 2.3.3 is the last to read; its
one quirk, a foot body at ``pos="0.13/2 0 0.1"``, is read as old MuJoCo read it (0.13). Writes
``tests/data/walker_facts.json``: sizes, masses, inertias, gears, joint ranges and axes, and
the rest pose's geom and site positions of each walker.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import mujoco
import numpy as np

RELEASE = {"WalkerHopper": "WalkersHopper", "WalkerHalfHumanoid": "WalkersHalfhumanoid",
           "WalkerOstrich": "WalkersOstrich", "WalkerWolf": "WalkersHalfcheetah",
           "WalkerHorse": "WalkersFullcheetah", "WalkerKangaroo": "WalkersKangaroo"}


def facts(xml: str) -> dict:
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r = lambda a: np.round(np.asarray(a, float), 6).tolist()  # noqa: E731
    return {"nq": m.nq, "nv": m.nv, "nu": m.nu, "nbody": m.nbody, "nsite": m.nsite,
            "timestep": m.opt.timestep, "total_mass": float(m.body_mass.sum()),
            "body_mass": r(m.body_mass), "body_inertia": r(m.body_inertia),
            "gear": r(m.actuator_gear[:, 0]), "jnt_range": r(m.jnt_range),
            "jnt_axis": r(m.jnt_axis), "dof_damping": r(m.dof_damping),
            "dof_armature": r(m.dof_armature), "geom_size": r(m.geom_size),
            "geom_friction": r(m.geom_friction), "geom_xpos": r(d.geom_xpos),
            "site_xpos": r(d.site_xpos), "joints": [m.joint(i).name for i in range(m.njnt)]}


def main() -> None:
    folder = Path(sys.argv[1])
    out = {name: facts((folder / f"{release}.xml").read_text().replace("0.13/2", "0.13"))
           for name, release in RELEASE.items()}
    target = Path(__file__).resolve().parents[1] / "tests" / "data" / "walker_facts.json"
    target.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {target} (MuJoCo {mujoco.__version__})")


if __name__ == "__main__":
    main()
