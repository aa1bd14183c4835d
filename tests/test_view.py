"""The 3-D replay (varigain.output.replay, varigain view) and report.html, in a real browser.

The browser tests drive Debian's Chromium, headless, through its chromedriver (Selenium).
Without them the browser tests skip, unless VARIGAIN_REQUIRE_BROWSER=1 (as .ci/run sets,
after installing Chromium), which makes a missing browser fail. Their screenshots are kept
in ``test-artifacts/`` at the repository's root (or $VARIGAIN_ARTIFACTS).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from varigain import scenario
from varigain.app.cli import main
from varigain.output import pictures, replay
from varigain.sim.simulate import simulate

pytest.importorskip("meshcat", reason="the view extra (meshcat) is not installed")

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("VARIGAIN_ARTIFACTS", ROOT / "test-artifacts"))
#: A short paper run: two laws, 6 s, no checks (the replay is what is tested here).
SHORT = ["--set", "simulation.horizon=6", "--set", "metrics.steady_start=3",
         "--set", "sweep.coulomb_scales=[0.0]", "--no-checks",
         "--controller", "constant", "--controller", "variable"]  # fmt: skip


def _browser_missing() -> str | None:
    for tool in ("chromium", "chromedriver"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install chromium chromium-driver)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (the test extra)"
    return None


NO_BROWSER = _browser_missing()
needs_browser = pytest.mark.skipif(
    NO_BROWSER is not None and os.environ.get("VARIGAIN_REQUIRE_BROWSER") != "1",
    reason=f"no browser: {NO_BROWSER}",
)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "paper"
    assert main(["paper", "--out", str(out), *SHORT]) == 0
    return out


@pytest.fixture(scope="module")
def browser():
    assert NO_BROWSER is None, NO_BROWSER
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    # headless WebGL on the CPU: SwiftShader, which Chromium now enables only when asked
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                "--window-size=1200,800"):  # fmt: skip
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
    yield driver
    driver.quit()


def _pixels(png: bytes) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def _keep(png: bytes, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / name
    path.write_bytes(png)
    return path


def _errors(driver) -> list[dict]:
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def _orange(img: np.ndarray) -> int:
    """Pixels of the second law's arm colour (tab:orange, 0xFF7F0E) under Lambert shading:
    red well above green well above blue. Neither the sky, the grid nor the plane is."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.count_nonzero((r > 90) & (g > 0.3 * r) & (g < 0.7 * r) & (b < 0.25 * r)))


def _wait(driver, script: str, timeout: float = 30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"the page did not get there in {timeout:g} s: {script}")


# -- the scene, without a browser ------------------------------------------------------------


@pytest.mark.parametrize("name", ["puma560", "planar2", "panda"])
def test_the_replays_kinematics_are_the_chains_own(name):
    """The bodies' poses the replay animates put the tool where the chain's position has it."""
    from varigain.robots.registry import model

    try:
        robot = model(name)
    except Exception as exc:  # panda needs the robots extra
        pytest.skip(str(exc))
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits.T
    q = rng.uniform(lo, hi, size=(5, robot.dof))
    tool = pictures.tool_points(robot, pictures.body_poses(robot, q))
    for k in range(len(q)):
        want = robot.position(q[k])
        assert np.allclose(tool[k, list(robot.workspace_axes)], want, atol=1e-12)


def test_the_replay_is_one_page_that_needs_no_network():
    doc, _ = scenario.load_document("paper")
    exp = scenario.build(scenario.apply_overrides(doc, ["simulation.horizon=6",
                         "metrics.steady_start=3"]), only=["variable"])  # fmt: skip
    c = exp.controllers[0]
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    page = replay.page(replay.Scene(exp.plant.robot, {"variable": res}, exp.plant.contact, "t"))
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=\"(?!data:)", page)
    assert '<link rel="icon" href="data:,">' in page  # no request for a favicon
    readout = json.loads(page.split("var VARIGAIN = ")[1].split(";\n")[0])
    law = readout["laws"]["variable"]
    assert len(law["t"]) == 6 * replay.FPS + 1 and law["t"][-1] == pytest.approx(6.0)
    k = len(law["t"]) // 2
    i = int(np.searchsorted(res.t, law["t"][k] - 1e-12))
    assert law["force_N"][k] == pytest.approx(np.linalg.norm(res.force[i]), abs=1e-3)


def test_a_run_writes_report_html_with_its_figures_inline_and_claims_first(results):
    page = (results / "report.html").read_text()
    md = (results / "report.md").read_text()
    figures = re.findall(r"\]\(([^)]+\.png)\)", md)
    assert figures and all(f"]({f})" not in page for f in figures)
    assert page.count('src="data:image/png;base64,') == len(figures)
    order = [
        page.index(f"<h2>{h}</h2>")
        for h in ("The paper's claims, with verdicts", "3-D replay", "Metrics", "Figures")
    ]
    assert order == sorted(order)
    assert (
        'srcdoc="' in page
        and "replay.html" in json.loads((results / ".varigain-results.json").read_text())["files"]
    )


# -- bad input ------------------------------------------------------------------------------


def test_view_refuses_what_it_cannot_show(tmp_path, results, capsys):
    (tmp_path / "mine").mkdir()
    for args, says in (
        (
            [str(tmp_path / "mine")],
            "expected a results folder (varigain run or paper) or a sweep store with --point KEY",
        ),
        ([str(tmp_path / "none")], "it does not exist"),
        ([str(results), "--controller", "nope"], "--controller 'nope' is not in the results"),
        ([str(results), "--point", "abc"], "expected a sweep store"),
        ([str(results), "--port", "0"], "--port: expected a port from 1 to 65535; got 0"),
    ):
        assert main(["view", *args]) == 2, args
        assert says in capsys.readouterr().err, args


def test_view_refuses_a_port_in_use(results, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["view", str(results), "--port", str(port)]) == 2
    assert f"--port {port}: the port is in use" in capsys.readouterr().err


def test_a_store_point_is_replayed_from_its_records(tmp_path, capsys):
    from varigain.app import view
    from varigain.sweep.store import Store

    out = tmp_path / "s"
    assert main(["sweep", "planar", "--out", str(out), "--grid",
                 "plant.friction.coulomb_scale=0,0.2", "--workers", "1", "--records",
                 "--set", "simulation.horizon=1", "--set", "metrics.steady_start=0.5"]) == 0  # fmt: skip
    df = Store(out).frame()
    key = str(df["key"].iloc[0])
    rp = view.of_point(out, key)
    assert rp.laws == (df["controller"].iloc[0],) and "MeshCat.Viewer" in rp.page
    assert (out / "report.html").is_file()
    # a point without records, and a store swept without --records
    assert main(["view", str(out), "--point", "0000"]) == 2
    assert "the point has no records (records/0000.npz and .json); points with records: " in (
        capsys.readouterr().err
    )
    bare = tmp_path / "bare"
    assert main(["sweep", "planar", "--out", str(bare), "--grid",
                 "plant.friction.coulomb_scale=0", "--workers", "1",
                 "--set", "simulation.horizon=1", "--set", "metrics.steady_start=0.5"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["view", str(bare), "--point", key]) == 2
    assert "this store has none: run the sweep with --records" in capsys.readouterr().err


# -- in the browser ---------------------------------------------------------------------------


@needs_browser
def test_report_html_opens_from_disk_with_everything_drawn(browser, results):
    browser.get((results / "report.html").as_uri())
    _wait(browser, "return document.readyState === 'complete'")
    loaded = _wait(browser, "const i = Array.from(document.images); return i.length > 0 && "
                   "i.every(x => x.complete && x.naturalWidth > 0) && i.length")  # fmt: skip
    assert loaded >= 10
    frame = browser.find_element("css selector", "iframe.replay")
    browser.execute_script("arguments[0].scrollIntoView()", frame)
    browser.switch_to.frame(frame)
    _wait(browser, "return typeof viewer !== 'undefined' && viewer.animator.duration > 0")
    browser.switch_to.default_content()
    time.sleep(1.0)
    png = browser.get_screenshot_as_png()
    _keep(png, "report_html.png")
    img = _pixels(png)
    assert img.std() > 20 and _orange(img) > 200
    assert _errors(browser) == []


@needs_browser
def test_the_replay_is_served_drawn_and_moves_with_its_slider(browser, results):
    from selenium.webdriver.common.action_chains import ActionChains

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "varigain.app.entry", "view", str(results), "--controller",
           "variable", "--port", str(port)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert f"at http://127.0.0.1:{port}/?controller=variable" in line, (line, proc.stderr)
        browser.get(f"http://127.0.0.1:{port}/?controller=variable")
        _wait(browser, "return typeof viewer !== 'undefined' && viewer.animator.duration > 0")
        time.sleep(1.0)
        first = browser.get_screenshot_as_png()
        _keep(first, "replay_t0.png")
        a = _pixels(first)
        assert a.std() > 20, "the canvas is blank"
        assert _orange(a) > 200, "the arm's colour is not in the picture"
        # the time slider of MeshCat's Animations folder, dragged as a user would
        browser.find_element("css selector", ".dg .close-button").click()
        slider = _wait(browser, "const s = Array.from(document.querySelectorAll("
                       "'.dg li.has-slider')).find(li => li.textContent.includes('time'));"
                       " return s ? s.querySelector('.slider') : null")  # fmt: skip
        width = slider.size["width"]
        ActionChains(browser).move_to_element_with_offset(slider, int(0.3 * width), 0).click(
        ).perform()  # fmt: skip
        t = _wait(browser, "return viewer.animator.time > 0.5 && viewer.animator.time")
        time.sleep(0.5)
        second = browser.get_screenshot_as_png()
        _keep(second, "replay_slider.png")
        b = _pixels(second)
        assert 2.0 < t < 5.0, t
        moved = np.abs(a - b).max(axis=2) > 30
        assert moved.mean() > 0.002, moved.mean()  # the arm moved, not only the time's text
        assert f"t = {t:.3f} s" in browser.find_element("id", "varigain-time").text
        assert _errors(browser) == []
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "replay stopped" in out


def test_a_urdf_arms_meshes_sit_where_pinocchio_places_them():
    """Each collision mesh of the Panda, placed on its body as the replay places it, is where
    Pinocchio's own geometry model puts it (updateGeometryPlacements) at random joint angles."""
    pin = pytest.importorskip("pinocchio")
    from varigain.robots.registry import model
    from varigain.robots.urdf import packaged_urdf

    try:
        robot = model("panda")
    except Exception as exc:  # the robots extra
        pytest.skip(str(exc))
    urdf = packaged_urdf("panda")
    share = next(p for p in urdf.parents if (p / "example-robot-data").is_dir())
    full = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(full, str(urdf), pin.GeometryType.COLLISION,
                                 package_dirs=str(share))  # fmt: skip
    mine = [v for v in robot.visuals if v.kind == "collision"]
    # the URDF's meshes (its spheres and cylinders are not drawn by the replay)
    files = [i for i, g in enumerate(geom.geometryObjects) if g.meshPath.endswith(".stl")]
    assert len(mine) == len(files) > 5
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(*robot.joint_limits.T)
        qf = pin.neutral(full)
        for name, value in zip(robot.joint_names, q, strict=True):
            qf[full.idx_qs[full.getJointId(name)]] = value
        data, gdata = full.createData(), geom.createData()
        pin.forwardKinematics(full, data, qf)
        pin.updateGeometryPlacements(full, data, geom, gdata)
        poses = pictures.body_poses(robot, q[None, :])[0]
        for i in files:
            g = geom.geometryObjects[i]
            v = next(v for v in mine if Path(v.file).samefile(g.meshPath))
            body = np.eye(4) if v.body == 0 else poses[v.body - 1]
            want = gdata.oMg[i].homogeneous @ np.diag([*g.meshScale, 1.0])
            assert np.allclose(body @ v.placement, want, atol=1e-9), g.name


def test_msgpacks_c_packer_writes_what_meshcats_own_would():
    """The replay packs with msgpack's C packer where it is installed: MeshCat's umsgpack
    gives the same bytes for every command of a scene (arrays as typed Ext included)."""
    pytest.importorskip("msgpack")
    import umsgpack

    doc, _ = scenario.load_document("planar")
    exp = scenario.build(scenario.apply_overrides(doc, ["simulation.horizon=1",
                         "metrics.steady_start=0.5"]))  # fmt: skip
    runs = {c.name: simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
            for c in exp.controllers}  # fmt: skip
    scene = replay.Scene(exp.plant.robot, runs, None, "planar")
    sent = []
    cmd = replay._Commands()
    original = cmd.send
    cmd.send = lambda c: (sent.append(c), original(c))  # type: ignore[method-assign]
    for law, colour in zip(runs, replay.ARM_COLOURS, strict=False):
        replay._arm(cmd, scene, law, colour, {})
    assert len(sent) == len(cmd.packed) > 10
    for c, packed in zip(sent, cmd.packed, strict=True):
        assert packed == umsgpack.packb(c.lower())
