"""Build hook: the single-scenario driver compiled ahead of time into the wheel.

``ism_robot.kernels.aot.build`` compiles it with numba (about 15 s); the wheel then holds the
extension module and its fingerprint, and is tagged for this platform. If the compile fails
(no C compiler, ...), the wheel is built without it and the driver is compiled on its first use,
as before: a warning says so.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from hatchling.builders.hooks.plugin.interface import BuildHookInterface


class AheadOfTimeDriver(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict) -> None:
        if self.target_name != "wheel" or os.environ.get("ISM_ROBOT_AOT") == "0":
            return
        root = Path(self.root)
        editable = version == "editable"
        # An editable install imports the source tree: the module goes beside the kernels there.
        out = root / "src" / "ism_robot" / "kernels" if editable else Path(tempfile.mkdtemp(prefix="ism-aot-"))
        # pip's isolated build environment reaches the child through PYTHONPATH: prepend, not replace.
        path = os.pathsep.join(p for p in (str(root / "src"), os.environ.get("PYTHONPATH", "")) if p)
        env = dict(os.environ, PYTHONPATH=path, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="ism-aot-nb-"))
        build = "import sys; from ism_robot.kernels.aot import build; print(*build(sys.argv[1]))"
        proc = subprocess.run([sys.executable, "-c", build, str(out)], cwd=root, env=env, capture_output=True,
                              text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            self.app.display_warning(f"ism_robot: the driver was not compiled ahead of time ({tail}); it will be "
                                     "compiled on its first use")
            return
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        if not editable:
            for line in proc.stdout.split():
                path = Path(line)
                build_data["force_include"][str(path)] = f"ism_robot/kernels/{path.name}"
