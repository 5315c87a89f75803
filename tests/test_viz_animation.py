"""The HTML animation: it opens in a real browser, shows the arm, and moves as simulated."""

from __future__ import annotations

import json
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
