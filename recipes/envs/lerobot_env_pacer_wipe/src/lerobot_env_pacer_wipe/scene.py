"""MuJoCo scene: the Franka Panda of ``gymnasium-robotics`` over a wiping table (paper Sec. 4).

The Panda MJCF ships inside the ``gymnasium_robotics`` wheel (``kitchen_franka/franka_assets``); its
``assets.xml`` names the mesh folder relative to the scene file, so the scene XML is written at run time into
a cache directory beside a symlink (or copy) of ``franka_assets/``. Nothing is downloaded.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import tempfile
from pathlib import Path

import mujoco

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
EE_SITE = "end_effector"
TABLE_TOP_Z = 0.40
"""Height of the table top (m); the end effector wipes just above it."""

_SCENE_TEMPLATE = """<mujoco model="pacer_franka_wipe">
  <include file="franka_assets/assets.xml"/>
  <option timestep="{timestep}" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
  </visual>
  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1=".2 .3 .4" rgb2=".1 .15 .2"
             width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light directional="true" diffuse=".8 .8 .8" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" material="floor_mat"/>
    <geom name="table" type="box" pos="{cx} {cy} {table_half_z}" size="0.35 0.35 {table_half_z}"
          rgba=".75 .65 .5 1"/>
    <site name="reference_circle" type="cylinder" pos="{cx} {cy} {table_z}" size="{radius} 0.0005"
          rgba=".2 .8 .2 .35"/>
    <camera name="top" pos="{cx} {cy} 1.6" xyaxes="0 -1 0 1 0 0"/>
    <include file="franka_assets/chain.xml"/>
  </worldbody>
  <include file="franka_assets/actuator.xml"/>
</mujoco>
"""


def franka_assets_dir() -> Path:
    """The ``franka_assets`` folder inside the installed ``gymnasium_robotics`` package."""
    spec = importlib.util.find_spec("gymnasium_robotics")  # located, not imported (its import is slow)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("the Franka scene needs gymnasium-robotics: pip install 'gymnasium-robotics>=1.3'")
    package = Path(next(iter(spec.submodule_search_locations)))
    path = package / "envs" / "assets" / "kitchen_franka" / "franka_assets"
    if not (path / "chain.xml").is_file():
        raise FileNotFoundError(f"Franka MJCF not found at {path}: reinstall gymnasium-robotics (>=1.3)")
    return path


def _scene_dir() -> Path:
    """A per-user cache folder holding a link to ``franka_assets`` (created once)."""
    root = Path(os.environ.get("PACER_WIPE_CACHE", Path(tempfile.gettempdir()) / f"pacer_wipe_{os.getuid()}"))
    root.mkdir(parents=True, exist_ok=True)
    link = root / "franka_assets"
    if not link.exists():
        try:
            link.symlink_to(franka_assets_dir(), target_is_directory=True)
        except FileExistsError:
            pass
        except OSError:  # filesystems without symlinks
            shutil.copytree(franka_assets_dir(), link, dirs_exist_ok=True)
    return root


def scene_xml(
    center: tuple[float, float], radius: float, timestep: float, width: int = 320, height: int = 320
) -> str:
    """The scene's MJCF text (table centred under the wiping circle)."""
    return _SCENE_TEMPLATE.format(
        timestep=timestep,
        width=width,
        height=height,
        cx=center[0],
        cy=center[1],
        table_half_z=TABLE_TOP_Z / 2,
        table_z=TABLE_TOP_Z + 0.0005,
        radius=radius,
    )


def load_model(
    center: tuple[float, float], radius: float, timestep: float, width: int = 320, height: int = 320
) -> mujoco.MjModel:
    """Write the scene beside ``franka_assets`` and compile it."""
    xml = scene_xml(center, radius, timestep, width, height)
    folder = _scene_dir()
    path = folder / f"scene_{hashlib.sha1(xml.encode()).hexdigest()[:12]}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(xml)
        tmp.replace(path)
    return mujoco.MjModel.from_xml_path(str(path))
