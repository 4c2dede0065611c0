"""
The Fast DDS profile every ipc_lmi process runs with (``config/fastdds.xml``).

Pure: no rclpy. ``use_project_profile`` must run before ``rclpy.init`` creates the DDS
participant; a profile the environment already names is left in force (the user's choice).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import MutableMapping

from ipc_lmi.physical import default_config_dir

# The variable Fast DDS 2.x (ROS 2 Jazzy) reads its XML profiles from.
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE_NAME = 'fastdds.xml'


def project_profile() -> Path:
    """Return the installed (or source tree's) ``config/fastdds.xml``."""
    return default_config_dir() / PROFILE_NAME


def use_project_profile(environ: MutableMapping[str, str] = os.environ) -> str:
    """
    Name the project's profile in ``environ`` unless one is named already; return the one in force.

    An empty value counts as unset. Children started with this environment inherit it.
    """
    if not environ.get(PROFILE_VARIABLE):
        environ[PROFILE_VARIABLE] = str(project_profile())
    return environ[PROFILE_VARIABLE]
