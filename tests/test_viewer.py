"""Tests for bcz_lib.viewer (chapter 1: the robot and scene in meshcat)."""

from __future__ import annotations

import base64
import importlib.util
import os
import re
import shutil
import subprocess
from pathlib import Path

import meshcat.geometry as g
import meshcat.visualizer
import mujoco
import numpy as np
import pytest
import umsgpack
from meshcat.commands import SetObject, SetTransform
from PIL import Image

from bcz_lib.viewer import MeshcatScene, geom_rgba

REPO = Path(__file__).resolve().parents[1]

# Every geom type the viewer draws, plus two it must skip (collision group 3, alpha 0).
XML = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1" scale=".3 .3 .3"/>
    <material name="blue" rgba="0 0 1 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3"/>
    <geom name="floor" type="plane" size="1 1 .1" rgba=".8 .8 .8 1"/>
    <body name="red_box" pos="0 0 .3">
      <freejoint/>
      <geom name="box" type="box" size=".3 .3 .3" rgba="1 0 0 1"/>
    </body>
    <body name="shapes" pos=".8 0 .2">
      <geom name="sphere" type="sphere" size=".1" material="blue"/>
      <geom name="cylinder" type="cylinder" size=".05 .1" pos="0 .3 0"/>
      <geom name="capsule" type="capsule" size=".05 .1" pos="0 -.3 0"/>
      <geom name="ellipsoid" type="ellipsoid" size=".1 .05 .02" pos=".2 0 0"/>
      <geom name="mesh" type="mesh" mesh="tet" pos="-.2 0 0"/>
      <geom name="collision_only" type="box" size=".1 .1 .1" group="3"/>
      <geom name="invisible" type="sphere" size=".1" rgba="1 1 1 0"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture()
def world() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.fixture()
def sent(monkeypatch: pytest.MonkeyPatch) -> list:
    """Every meshcat command sent to the server (still forwarded to it)."""
    log: list = []
    original = meshcat.visualizer.ViewerWindow.send

    def send(self, command):  # noqa: ANN001
        log.append(command)
        return original(self, command)

    monkeypatch.setattr(meshcat.visualizer.ViewerWindow, "send", send)
    return log


def _objects(log: list) -> dict[str, SetObject]:
    return {c.path.lower(): c for c in log if isinstance(c, SetObject)}


def _transforms(log: list) -> list[SetTransform]:
    return [c for c in log if isinstance(c, SetTransform)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_every_primitive_becomes_meshcat_geometry(world, sent) -> None:
    model, data = world
    with MeshcatScene(model, data) as scene:
        objs = _objects(sent)  # path /meshcat/mujoco/<body>/geom<i>_<name>/<shape>
        by_name = {"/".join(p.split("/")[-2:]).split("_", 1)[1]: c for p, c in objs.items()}
        kinds = {k: type(c.object.geometry) for k, c in by_name.items()}
        assert kinds == {
            "floor/plane": g.Box, "box/box": g.Box, "sphere/sphere": g.Sphere,
            "cylinder/cylinder": g.Cylinder, "capsule/cylinder": g.Cylinder,
            "capsule/cap_top": g.Sphere, "capsule/cap_bottom": g.Sphere,
            "ellipsoid/ellipsoid": g.Ellipsoid, "mesh/mesh": g.TriangularMeshGeometry,
        }  # collision_only (group 3) and invisible (alpha 0) are skipped
        assert by_name["box/box"].object.material.color == 0xFF0000
        assert by_name["sphere/sphere"].object.material.color == 0x0000FF  # from mat_rgba
        assert np.allclose(geom_rgba(model, model.geom("sphere").id), [0, 0, 1, 1])
        assert by_name["box/box"].object.geometry.lengths.tolist() == pytest.approx([.6, .6, .6])
        mesh = by_name["mesh/mesh"].object.geometry
        assert mesh.vertices.shape == (model.mesh_vertnum[0], 3)
        assert mesh.faces.shape == (model.mesh_facenum[0], 3)
        # meshcat cylinders run along Y: the sub-node turns Y into MuJoCo's Z.
        cyl = [t for t in _transforms(sent) if t.path.lower().endswith("_cylinder/cylinder")]
        assert cyl and np.allclose(cyl[0].matrix[:3, :3] @ [0, 1, 0], [0, 0, 1])
        # objects are grouped under one node per body
        assert set(scene.body_paths.values()) == {"body0_world", "body1_red_box", "body2_shapes"}
        assert all(p.startswith("/meshcat/mujoco/body") for p in objs)


def test_update_sets_one_transform_per_body(world, sent) -> None:
    model, data = world
    with MeshcatScene(model, data) as scene:
        sent.clear()
        data.qpos[:3] = [0.1, -0.2, 0.7]
        mujoco.mj_forward(model, data)
        scene.update(data)
        moves = {t.path.lower(): t.matrix for t in _transforms(sent)}
        assert len(sent) == len(moves) == len(scene.body_paths) == 3
        box = moves["/meshcat/mujoco/body1_red_box"]
        assert np.allclose(box[:3, 3], [0.1, -0.2, 0.7])
        assert np.allclose(box[:3, :3], data.xmat[1].reshape(3, 3))


def test_record_builds_an_animation(world) -> None:
    model, data = world
    qpos = np.tile(model.qpos0, (5, 1))
    qpos[:, 2] = np.linspace(0.3, 1.0, 5)
    with MeshcatScene(model) as scene:
        anim = scene.record(qpos, fps=10)
        clip = anim.clips[scene.root.path.append("body1_red_box")]
        assert clip.fps == 10
        z = [v[2] for v in clip.tracks["position"].values]
        assert clip.tracks["position"].frames == [0, 1, 2, 3, 4]
        assert z == pytest.approx(qpos[:, 2].tolist())
        assert len(anim.clips) == 3
        anim2 = scene.record([data, (model, data)])  # MjData and (model, data) frames
        assert len(anim2.clips[scene.root.path.append("body1_red_box")].tracks["position"].frames) == 2
        with pytest.raises(ValueError, match="qpos"):
            scene.record([np.zeros(3)])
        assert "set_animation" in _decode(scene.static_html())


def test_close_terminates_the_server_process(world) -> None:
    model, data = world
    scene = MeshcatScene(model, data)
    pid = scene.server_proc.pid
    assert _alive(pid) and scene.live_url().startswith("http://")
    scene.close()
    assert not _alive(pid) and scene.closed
    assert scene.server_proc.returncode is not None
    scene.close()  # idempotent
    with MeshcatScene(model) as scene2:
        pid2 = scene2.server_proc.pid
    assert not _alive(pid2)


def _decode(html: str) -> dict[str, list[str]]:
    """The meshcat commands embedded in a static page: {type: [paths]}."""
    out: dict[str, list[str]] = {}
    for b64 in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html):
        cmd = umsgpack.unpackb(base64.b64decode(b64))
        out.setdefault(cmd["type"], []).append(cmd["path"])
    return out


def test_static_html_is_self_contained(world) -> None:
    model, data = world
    with MeshcatScene(model, data) as scene:
        html = scene.static_html()
        inline = scene.display_inline(height=300)
    assert not re.search(r"<script[^>]+src=", html) and "<link" not in html
    urls = set(re.findall(r"https?://[^\s\"')]+", html))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls  # a DOM namespace, not a fetch
    cmds = _decode(html)
    assert len(cmds["set_object"]) == 9
    assert "/meshcat/mujoco/body1_red_box" in cmds["set_transform"]
    assert "srcdoc=" in inline.data and "300px" in inline.data and "&quot;" in inline.data
    assert '<iframe sandbox="allow-scripts" ' in inline.data  # its own origin: scripts alone


def _franka() -> mujoco.MjModel:
    """The Franka Panda arm of the installed gymnasium-robotics package (no copy)."""
    spec_ = importlib.util.find_spec("gymnasium_robotics")
    assert spec_ is not None and spec_.origin is not None
    d = Path(spec_.origin).parent / "envs/assets/kitchen_franka/franka_assets"
    xml = (f'<mujoco><include file="{d}/assets.xml"/><worldbody><light pos="1 1 3"/>'
           f'<include file="{d}/chain.xml"/></worldbody><include file="{d}/actuator.xml"/></mujoco>')
    spec = mujoco.MjSpec.from_string(xml)
    spec.meshdir = ""
    for m in spec.meshes:  # the parser prefixes the include's folder; meshes live in meshes/
        m.file = str(d / "meshes" / os.path.relpath(m.file, d))
    return spec.compile()


def test_franka_panda_visual_meshes_only(sent) -> None:
    model = _franka()
    with MeshcatScene(model) as scene:
        objs = _objects(sent)
        assert len(objs) == 11  # 11 visual meshes; the group-3 collision geoms are skipped
        assert all(isinstance(c.object.geometry, g.TriangularMeshGeometry) for c in objs.values())
        assert len(scene.body_paths) == 10


# -- headless Chromium ------------------------------------------------------------

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
    "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--window-size=640,480",
    "--virtual-time-budget=3000",
]


@pytest.fixture(scope="module")
def chromium() -> str:
    """Path of Debian's chromium; installed by .ci/install_chromium.sh when missing
    and this is root with apt (the CI runs that script beforehand)."""
    exe = shutil.which("chromium")
    if exe is None and os.geteuid() == 0 and shutil.which("apt-get"):
        subprocess.run(["bash", str(REPO / ".ci/install_chromium.sh")], check=False)
        exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("chromium is not installed: run `bash .ci/install_chromium.sh` "
                    "(or `apt-get install -y chromium`) and re-run the tests")
    return exe


def _screenshot(chromium: str, html: str, tmp: Path, name: str) -> np.ndarray:
    page, png = tmp / f"{name}.html", tmp / f"{name}.png"
    page.write_text(html)
    cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp / ('profile_' + name)}",
           f"--screenshot={png}", page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert png.exists(), f"no screenshot ({proc.returncode}): {proc.stderr[-2000:]}"
    return np.asarray(Image.open(png).convert("RGB"), dtype=int)


def test_static_html_renders_in_headless_chromium(world, chromium, tmp_path) -> None:
    model, data = world
    with MeshcatScene(model, data) as scene:
        scene.set_camera([1.6, 0.0, 0.9])
        img = _screenshot(chromium, scene.static_html(), tmp_path, "primitives")
    r, gr, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 150) & (gr < 60) & (b < 60)  # meshcat's background is a blue gradient
    assert red.mean() > 0.03, f"only {red.mean():.2%} red pixels: WebGL drew nothing?"


def test_franka_panda_renders_in_headless_chromium(chromium, tmp_path) -> None:
    model = _franka()
    data = mujoco.MjData(model)
    data.qpos[:7] = [0, -0.5, 0, -2.0, 0, 1.6, 0.8]
    mujoco.mj_forward(model, data)
    with MeshcatScene(model, data) as scene:
        scene.set_camera([1.1, 0.7, 0.8])
        robot = _screenshot(chromium, scene.static_html(), tmp_path, "franka")
        scene.root.delete()
        empty = _screenshot(chromium, scene.static_html(), tmp_path, "empty")
    changed = (np.abs(robot - empty).max(axis=-1) > 40).mean()
    assert changed > 0.02, f"the robot changed only {changed:.2%} of the pixels"
