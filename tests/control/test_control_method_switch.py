"""A session whose user can switch the IK method (teleop `m`, the UI) loads every method's
kernels before its first cycle: pinv's and sdls's are their own specialisation, seconds of
compiling on a fresh machine, which inside a running loop would starve the servos' watchdog."""

from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = """
import json, sys
from numba.core.registry import CPUDispatcher
from armctl.config import default_config
from armctl.control.loop import with_method
from armctl.control.session import session
from armctl.kinematics.settings import METHODS
from armctl.kinematics.targets import Target

def loaded():
    out = {}
    for name, mod in list(sys.modules.items()):
        if name.startswith("armctl."):
            for attr, obj in vars(mod).items():
                if isinstance(obj, CPUDispatcher):
                    out[f"{name}.{attr}"] = len(obj.signatures)
    return out

config = default_config()
with session(config, "sim", switchable=SWITCHABLE) as ctl:
    ctl.set_targets([Target(config.arm.n - 1, (0.18, -0.06))])
    ctl.run(5)  # the session's own method first: what its cycles need beyond the IK is loaded
    before = loaded()
    for method in METHODS:
        ctl.set_settings(with_method(ctl.settings, method=method))
        ctl.run(5)
    after = loaded()
print(json.dumps(sorted(k for k in after if after[k] > before.get(k, 0))))
"""


def kernels_loaded_by_cycles(switchable: bool) -> list[str]:
    """The armctl kernels that got a new specialisation (loaded from numba's cache or compiled)
    while cycles ran after a switch of method; a fresh process, so nothing an earlier test
    loaded counts."""
    out = subprocess.run([sys.executable, "-c", SCRIPT.replace("SWITCHABLE", str(switchable))],
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_switchable_session_compiles_nothing_when_the_method_changes() -> None:
    assert kernels_loaded_by_cycles(switchable=True) == []


def test_without_the_warm_up_the_first_pinv_cycle_would_load_kernels() -> None:
    assert kernels_loaded_by_cycles(switchable=False)  # what the warm-up saves the loop
