"""pip install on machines without ROS 2: the package plus its msg/, srv/, config/ and
security/ files.

Under ROS 2, CMakeLists.txt builds the interfaces with rosidl and installs the same Python
package; this file is not used there.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SHARED = ("msg", "srv", "action", "config", "security")


class BuildWithShare(build_py):
    """Copy msg/, srv/, action/, config/ and security/ into tube_modal_ros/share."""

    def run(self) -> None:
        super().run()
        here = Path(__file__).resolve().parent
        target = Path(self.build_lib) / "tube_modal_ros" / "share"
        for name in SHARED:
            if (here / name).is_dir():
                shutil.copytree(here / name, target / name, dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildWithShare})
