"""The HTML animation: it opens in a real browser, shows the arm, and moves as simulated."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest
from browser import Browser, screenshot_pixels

import taskspace_fsmc as tf
from taskspace_fsmc.viz.animation import animation_html, write_animation

ROBOT_COLOR = np.array([0xE0, 0x7B, 0x39]) / 255.0  # the skeleton's links


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


@pytest.fixture(scope="module")
def two_link_run():
    plant = tf.load_robot("two_link").task_model()
    estimate = tf.load_robot("two_link", estimated=True).task_model()
    gains = tf.FSMCGains(lam=[50, 100], K=[100, 200], A=[[90, 0], [0, 100]], gamma1=0.5,
                         gamma2=0.5)
    return tf.simulate(plant, tf.FuzzySlidingModeController(estimate, gains),
                       tf.Circle(center=[0.9, 0.9], radius=0.2, period=2.0),
                       tf.ConstantDisturbance([5.0, 5.0]), q0=np.array([0.09, 1.33]),
                       settings=tf.SimulationSettings(duration_s=2.0))


@pytest.fixture(scope="module")
def two_link_page(tmp_path_factory, two_link_run):
    path = tmp_path_factory.mktemp("anim") / "two_link.html"
    write_animation(two_link_run, tf.load_robot("two_link"), path, fps=30)
    return path


SEEK_AND_READ = """([t, path]) => {
  const a = viewer.animator;
  a.pause();
  a.seek(t);
  viewer.scene.updateMatrixWorld(true);
  const node = viewer.scene_tree.find(path.split('/').filter(x => x)).object;
  // pose in the scene's z-up frame (the viewer turns its scene root to three.js's y-up)
  const rel = viewer.scene.matrixWorld.clone().invert().multiply(node.matrixWorld);
  const segments = Object.values(viewer.scene_tree.find(['meshcat', 'paths', 'actual'])
      .children).map(n => n.object.visible);
  return {matrix: Array.from(rel.elements), shown: segments.filter(v => v).length,
          total: segments.length, duration: a.duration};
}"""


def test_page_loads_from_file_with_no_errors_and_no_requests(browser, two_link_page):
    page, log = browser.open(two_link_page)
    assert log.errors == []
    assert log.outside_requests == []
    assert log.requests == [two_link_page.resolve().as_uri()]
    assert page.evaluate("() => viewer.animator.actions.length") > 3
    page.close()


def test_screenshot_shows_the_arm(browser, two_link_page):
    page, _ = browser.open(two_link_page)
    page.evaluate("() => { viewer.animator.pause(); viewer.animator.seek(1.0); }")
    page.wait_for_timeout(200)
    shown = screenshot_pixels(page)
    page.evaluate("() => { viewer.scene_tree.find(['meshcat', 'robot']).object.visible = false;"
                  " viewer.set_dirty(); }")
    page.wait_for_timeout(200)
    hidden = screenshot_pixels(page)
    page.close()
    n = shown.shape[0] * shown.shape[1]
    assert shown.std() > 0.05  # not a blank canvas
    robot_like = np.linalg.norm(shown - ROBOT_COLOR, axis=2) < 0.25
    assert robot_like.sum() > 0.002 * n, "too few pixels of the links' colour"
    changed = np.abs(shown - hidden).max(axis=2) > 0.1
    assert changed.sum() > 0.005 * n, "hiding the robot changes (almost) nothing"


def test_seeking_shows_the_simulated_end_effector_pose(browser, two_link_page, two_link_run):
    robot = tf.load_robot("two_link")
    page, _ = browser.open(two_link_page)
    info = page.evaluate("() => TASKSPACE_FSMC_ANIMATION")
    times = np.asarray(info["frame_times_s"])
    assert info["duration_s"] == pytest.approx(two_link_run.t[-1])
    data = robot.model.createData()
    fid = robot.model.getFrameId(robot.frame)
    checks = [0, len(times) // 3, 2 * len(times) // 3, len(times) - 1]
    previous_shown = -1
    for i in checks:
        got = page.evaluate(SEEK_AND_READ, [float(times[i]), info["end_effector_path"]])
        M = np.array(got["matrix"]).reshape(4, 4, order="F")
        k = int(round(times[i] / two_link_run.settings.dt_s))
        pin.framesForwardKinematics(robot.model, data, two_link_run.q[k])
        np.testing.assert_allclose(M[:3, 3], data.oMf[fid].translation, atol=2e-5)
        np.testing.assert_allclose(M[:3, :3], data.oMf[fid].rotation, atol=2e-5)
        # the task-space position the simulation recorded (x, z for this arm)
        np.testing.assert_allclose(M[[0, 2], 3], two_link_run.x[k], atol=2e-5)
        assert got["duration"] == pytest.approx(two_link_run.t[-1], abs=1e-6)
        assert got["shown"] >= previous_shown  # the actual path is traced as time goes on
        previous_shown = got["shown"]
    assert previous_shown == got["total"]
    page.close()


def test_between_frames_the_pose_is_interpolated(browser, two_link_page, two_link_run):
    page, _ = browser.open(two_link_page)
    info = page.evaluate("() => TASKSPACE_FSMC_ANIMATION")
    t0, t1 = info["frame_times_s"][10:12]
    got = page.evaluate(SEEK_AND_READ, [0.5 * (t0 + t1), info["end_effector_path"]])
    page.close()
    p = np.array(got["matrix"]).reshape(4, 4, order="F")[[0, 2], 3]
    k0, k1 = (int(round(t / two_link_run.settings.dt_s)) for t in (t0, t1))
    np.testing.assert_allclose(p, 0.5 * (two_link_run.x[k0] + two_link_run.x[k1]), atol=1e-3)


@pytest.fixture(scope="module")
def ur5_run():
    robot = tf.load_robot("ur5")
    plant = robot.task_model()
    q0 = np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.0])
    x0 = plant.kinematics(q0, np.zeros(6))[0]
    gains = tf.FSMCGains(lam=[20] * 3, K=[30] * 3, A=np.diag([40.0] * 3), gamma1=0.5,
                         gamma2=0.5)
    ref = tf.Circle(center=x0 - [0.05, 0, 0], radius=0.05, period=2.0)
    result = tf.simulate(plant, tf.FuzzySlidingModeController(plant, gains), ref, q0=q0,
                         settings=tf.SimulationSettings(duration_s=0.3))
    return robot, result


def test_ur5_meshes_render_and_track(browser, tmp_path, ur5_run):
    robot, result = ur5_run
    path = write_animation(result, robot, tmp_path / "ur5.html", fps=30)
    assert path.stat().st_size < 6e6
    page, log = browser.open(path, settle_ms=800)
    assert log.errors == [] and log.outside_requests == []
    n_meshes = page.evaluate("() => Object.keys(viewer.scene_tree.find(['meshcat', 'robot', "
                             "'visuals']).children).length")
    assert n_meshes == 7  # base, shoulder, upper arm, forearm, three wrist links
    info = page.evaluate("() => TASKSPACE_FSMC_ANIMATION")
    got = page.evaluate(SEEK_AND_READ, [info["frame_times_s"][-1], info["end_effector_path"]])
    M = np.array(got["matrix"]).reshape(4, 4, order="F")
    np.testing.assert_allclose(M[:3, 3], result.x[-1], atol=2e-5)
    pixels = screenshot_pixels(page)
    page.close()
    light_grey = (pixels.min(axis=2) > 0.6) & (np.ptp(pixels, axis=2) < 0.08)  # the meshes
    assert light_grey.mean() > 0.01


def test_export_opens_no_socket_and_starts_no_process(tmp_path):
    """In a fresh interpreter: no bind/listen/connect, no subprocess, no LISTEN socket."""
    script = textwrap.dedent(f"""
        import json, os, socket, subprocess
        calls = []
        for name in ("bind", "listen", "connect", "connect_ex"):
            original = getattr(socket.socket, name)
            def spy(self, *args, _name=name, _original=original):
                calls.append(_name)
                return _original(self, *args)
            setattr(socket.socket, name, spy)
        popen_init = subprocess.Popen.__init__
        def popen_spy(self, *args, **kwargs):
            calls.append("Popen")
            return popen_init(self, *args, **kwargs)
        subprocess.Popen.__init__ = popen_spy

        def listening_inodes():
            mine = set()
            for fd in os.listdir("/proc/self/fd"):
                try:
                    target = os.readlink(f"/proc/self/fd/{{fd}}")
                except OSError:
                    continue
                if target.startswith("socket:["):
                    mine.add(target[8:-1])
            found = []
            for table in ("/proc/net/tcp", "/proc/net/tcp6"):
                if not os.path.exists(table):
                    continue
                for line in open(table).read().splitlines()[1:]:
                    cols = line.split()
                    if cols[3] == "0A" and cols[9] in mine:  # 0A: LISTEN
                        found.append(cols[1])
            return found

        import sys
        import numpy as np
        import taskspace_fsmc as tf
        from taskspace_fsmc.viz.animation import write_animation
        before = listening_inodes()
        robot = tf.load_robot("two_link")
        plant = robot.task_model()
        gains = tf.SlidingGains(lam=[5, 5], K=[1, 1], A=[[1, 0], [0, 1]])
        result = tf.simulate(plant, tf.SlidingModeController(plant, gains),
                             tf.Circle([0.9, 0.9], 0.2, 4.0), q0=np.array([0.09, 1.33]),
                             settings=tf.SimulationSettings(duration_s=0.05))
        write_animation(result, robot, {str(tmp_path / 'a.html')!r})
        print(json.dumps({{"calls": calls, "before": before, "after": listening_inodes(),
                          "zmq": "zmq" in sys.modules,
                          "meshcat": sorted(m for m in sys.modules if m.startswith("meshcat"))}}))
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, check=True)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["calls"] == []
    assert report["before"] == [] and report["after"] == []
    assert report["zmq"] is False and report["meshcat"] == []  # meshcat's server code unused
    assert (tmp_path / "a.html").stat().st_size > 5e5


def test_bad_arguments_are_named(two_link_run):
    with pytest.raises(tf.ShapeError, match="nq"):
        animation_html(two_link_run, tf.load_robot("ur5"))
    with pytest.raises(tf.InvalidParameterError, match="fps"):
        animation_html(two_link_run, tf.load_robot("two_link"), fps=0)
    with pytest.raises(tf.InvalidParameterError, match="frame"):
        animation_html(two_link_run, tf.load_robot("two_link"), frame="no_such_frame")


# --- camera, floor, the two paths, the player -------------------------------------------

#: a spatial arm written by hand: yaw, two pitch joints, a bent tool link; primitives only
THREE_JOINT_URDF = """<?xml version="1.0"?>
<robot name="three_joint">
  <link name="base_link">
    <inertial><mass value="2.0"/><origin xyz="0 0 0.05"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.08" length="0.1"/></geometry>
      <material name="grey"><color rgba="0.5 0.5 0.55 1"/></material></visual>
  </link>
  <link name="link1">
    <inertial><mass value="1.5"/><origin xyz="0 0 0.15"/>
      <inertia ixx="0.012" iyy="0.012" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry>
      <material name="orange"><color rgba="0.88 0.48 0.22 1"/></material></visual>
  </link>
  <link name="link2">
    <inertial><mass value="1.2"/><origin xyz="0.175 0 0"/>
      <inertia ixx="0.001" iyy="0.012" izz="0.012" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.05 0.05"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.75 1"/></material></visual>
  </link>
  <link name="link3">
    <inertial><mass value="0.8"/><origin xyz="0.12 0 -0.07"/>
      <inertia ixx="0.004" iyy="0.006" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 -0.075" rpy="0 2.111 0"/><geometry>
      <cylinder radius="0.025" length="0.29"/></geometry><material name="green">
      <color rgba="0.3 0.65 0.3 1"/></material></visual>
  </link>
  <link name="tool"/>
  <joint name="base_yaw" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="60" velocity="3"/></joint>
  <joint name="shoulder_pitch" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="80" velocity="3"/></joint>
  <joint name="elbow_pitch" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.35 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="40" velocity="3"/></joint>
  <joint name="tool_fixed" type="fixed"><parent link="link3"/><child link="tool"/>
    <origin xyz="0.25 0 -0.15"/></joint>
</robot>
"""

CAMERA_AND_FLOOR = """() => {
  const T = MeshCat.THREE;
  viewer.scene.updateMatrixWorld(true);
  const toScene = viewer.scene.matrixWorld.clone().invert();  // three.js world -> z-up world
  const cam = new T.Vector3(); viewer.camera.getWorldPosition(cam); cam.applyMatrix4(toScene);
  const dir = new T.Vector3(); viewer.camera.getWorldDirection(dir);
  dir.transformDirection(toScene);
  const box = (path) => { const b = new T.Box3().setFromObject(
      viewer.scene_tree.find(path).object); b.applyMatrix4(toScene);
      return [b.min.toArray(), b.max.toArray()]; };
  return {camera: cam.toArray(), direction: dir.toArray(), floor: box(['meshcat', 'floor']),
          robot: box(['meshcat', 'robot']),
          meshcat_grid_visible: viewer.scene_tree.find(['Grid']).object.visible};
}"""


@pytest.fixture(scope="module")
def three_joint_arm(tmp_path_factory):
    """The hand-written arm through simulate's defaults (circle, gains, estimate)."""
    from taskspace_fsmc.experiment import ExperimentSpec, run_experiment

    folder = tmp_path_factory.mktemp("three_joint")
    urdf = folder / "three_joint.urdf"
    urdf.write_text(THREE_JOINT_URDF)
    outcome = run_experiment(ExperimentSpec(robot=str(urdf), duration_s=1.5))
    page = write_animation(outcome.result, outcome.robot, folder / "three_joint.html")
    return outcome, page


@pytest.fixture(scope="module")
def ur5_page(tmp_path_factory, ur5_run):
    robot, result = ur5_run
    return write_animation(result, robot, tmp_path_factory.mktemp("ur5") / "ur5.html")


def _check_framing(page):
    got = page.evaluate(CAMERA_AND_FLOOR)
    floor_z = got["floor"][1][2]
    assert got["floor"][0][2] == pytest.approx(floor_z, abs=1e-9)  # a flat floor
    assert got["meshcat_grid_visible"] is False
    robot_lo, robot_hi = np.array(got["robot"][0]), np.array(got["robot"][1])
    assert floor_z <= robot_lo[2] + 1e-6, "the floor cuts through the arm"
    assert got["camera"][2] > floor_z + 0.05, "the camera is under (or on) the floor"
    assert got["direction"][2] < 0, "the camera does not look down"
    # the floor is under the whole arm, and the camera is outside the arm's box
    assert np.all(np.array(got["floor"][0][:2]) < robot_lo[:2])
    assert np.all(np.array(got["floor"][1][:2]) > robot_hi[:2])
    assert np.any((np.array(got["camera"]) < robot_lo) | (np.array(got["camera"]) > robot_hi))
    return got


@pytest.mark.parametrize("which", ["two_link", "ur5", "three_joint"])
def test_camera_looks_down_from_above_the_floor(browser, which, two_link_page, ur5_page,
                                                three_joint_arm):
    path = {"two_link": two_link_page, "ur5": ur5_page, "three_joint": three_joint_arm[1]}[which]
    page, log = browser.open(path)
    assert log.errors == []
    info = page.evaluate("() => TASKSPACE_FSMC_ANIMATION")
    for t in (0.0, info["duration_s"] / 2, info["duration_s"]):
        page.evaluate("(t) => taskspaceSeek(t)", t)
        _check_framing(page)
    page.close()


def test_actual_path_is_drawn_over_the_desired_one(browser, three_joint_arm):
    page, _ = browser.open(three_joint_arm[1])
    got = page.evaluate("""() => {
      const desired = viewer.scene_tree.find(['meshcat', 'paths', 'desired']).object.children[0];
      const segs = Object.values(viewer.scene_tree.find(['meshcat', 'paths', 'actual'])
          .children).map(n => n.object.children[0]);
      return {desired: [desired.renderOrder, desired.material.depthTest],
              actual: segs.map(s => [s.renderOrder, s.material.depthTest])};
    }""")
    page.evaluate("(t) => taskspaceSeek(t)", 1.5)
    page.wait_for_timeout(200)
    pixels = screenshot_pixels(page)
    page.close()
    assert got["actual"] and all(order > got["desired"][0] and depth is False
                                 for order, depth in got["actual"])
    red = np.linalg.norm(pixels - np.array([0xD6, 0x27, 0x28]) / 255.0, axis=2) < 0.2
    assert red.sum() > 100, "the actual (red) path is not on screen"


READOUT = re.compile(r"t = (?P<t>[\d.]+) s\s+\|e\| = (?P<e>[\d.e+-]+) mm \((?P<axes>[^)]*)\)")


def _scrub(page, t: float) -> str:
    """Move the scrubber as a person drags it, and read the readout."""
    page.evaluate("""(t) => { const s = document.getElementById('scrubber');
                     s.value = t; s.dispatchEvent(new Event('input', {bubbles: true})); }""", t)
    page.wait_for_timeout(50)
    return page.inner_text("#readout")


@pytest.mark.parametrize("which", ["two_link", "ur5"])
def test_readout_matches_the_simulation_at_seek_times(browser, which, two_link_page,
                                                      two_link_run, ur5_page, ur5_run):
    path, result = {"two_link": (two_link_page, two_link_run),
                    "ur5": (ur5_page, ur5_run[1])}[which]
    page, _ = browser.open(path)
    info = page.evaluate("() => TASKSPACE_FSMC_ANIMATION")
    frame_t = np.asarray(info["frame_times_s"])
    dt = result.settings.dt_s
    for t in np.linspace(0, result.t[-1], 5)[[0, 1, 2, 4]].tolist() + [0.37 * result.t[-1]]:
        text = _scrub(page, t)
        m = READOUT.search(text)
        assert m, text
        shown = frame_t[np.argmin(np.abs(frame_t - min(t, frame_t[-1])))]  # nearest frame
        k = int(round(shown / dt))
        assert float(m["t"]) == pytest.approx(result.t[k], abs=1e-3)
        assert float(m["e"]) == pytest.approx(np.linalg.norm(result.e[k]) * 1e3, rel=1e-3,
                                              abs=1e-6)
        assert m["axes"] == ", ".join(result.axes)
        # the scrubber snaps to that frame, and the arm shows the same instant: the end
        # effector is where the simulation had it
        got = page.evaluate(SEEK_AND_READ, [float(page.eval_on_selector(
            "#scrubber", "s => parseFloat(s.value)")), info["end_effector_path"]])
        M = np.array(got["matrix"]).reshape(4, 4, order="F")
        lin = [i for i, a in enumerate(result.axes) if a in "xyz"]
        np.testing.assert_allclose(M[["xyz".index(result.axes[i]) for i in lin], 3],
                                   result.x[k, lin], atol=2e-5)
    page.close()


def test_play_pause_button_and_scrubber_follow_the_animation(browser, two_link_page):
    page, _ = browser.open(two_link_page, settle_ms=300)
    page.wait_for_function("() => viewer.animator.actions.length > 0")  # loaded
    # a tenth of real time: on a loaded machine a click can take a second or two
    page.evaluate("() => { viewer.animator.mixer.timeScale = 0.1; }")
    button = page.locator("#play")
    # The page plays its 2 s once on load. Paused through the animator, not the button: a
    # click meant to pause could arrive after that playback ended and start it again (seen
    # on a loaded machine); the button's pause and play are clicked below.
    page.evaluate("() => { viewer.animator.pause(); taskspaceReadout(); }")  # + refresh
    assert page.evaluate("() => viewer.animator.playing") is False
    assert "play" in button.inner_text()
    _scrub(page, 0.2)
    button.click()
    assert page.evaluate("() => viewer.animator.playing") is True
    assert "pause" in button.inner_text()
    page.wait_for_function("() => parseFloat(document.getElementById('scrubber').value) > 0.25")
    button.click()
    later = page.evaluate("() => parseFloat(document.getElementById('scrubber').value)")
    assert later > 0.2  # it played on from where the scrubber was, and the scrubber followed
    assert page.evaluate("() => viewer.animator.playing") is False
    assert float(READOUT.search(page.inner_text("#readout"))["t"]) == pytest.approx(
        later, abs=0.05)
    page.close()
