"""The viewer's site: its files, its data, how it is written (staged, refused, replaced), and
the page itself in a real headless browser (Debian's chromium and chromium-driver, driven by
selenium): the frame count, navigation by keys, buttons and the trajectory, the corner overlay
against the truth, the layers, no console error, nothing but file:// loaded, a screenshot that
is not blank."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.core.reporting import OutputFolderError
from omnisynth.validate.dataset.load import load_dataset
from omnisynth.viewer.report import read_report
from omnisynth.viewer.site import build_site

CHROMIUM = shutil.which("chromium")
CHROMEDRIVER = shutil.which("chromedriver")
NO_BROWSER = ("Debian's chromium and chromium-driver are not installed (scripts/setup.sh "
              "installs them as root: apt-get install -y chromium chromium-driver)")
WINDOW = (1400, 2000)
"""The browser's window: tall enough for the whole page in the screenshot."""

pytestmark = pytest.mark.slow  # every test here builds a site from a rendered dataset


@pytest.fixture(scope="module")
def report(calib8_dataset, tmp_path_factory):
    """A real validate report of the dataset (our calibrator only)."""
    out = tmp_path_factory.mktemp("report") / "report"
    assert main(["validate", str(calib8_dataset), "--calibrator", "omnisynth", "--out",
                 str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def site(calib8_dataset, report, tmp_path_factory):
    dataset = load_dataset(calib8_dataset)
    out = tmp_path_factory.mktemp("site") / "site"
    seen = []
    summary = build_site(dataset, out, report=read_report(report, dataset),
                         progress=lambda done, total: seen.append((done, total)))
    assert seen == [(k, 8) for k in range(1, 9)]  # progress: every frame written
    assert summary["frames"] == 8
    return out


def page_data(site: Path) -> dict:
    text = (site / "index.html").read_text()
    blob = re.search(r'<script type="application/json" id="viewer-data">(.*?)</script>', text,
                     re.S).group(1)
    return json.loads(blob)


def truth(dataset: Path) -> list[dict]:
    return json.loads((dataset / "dataset.json").read_text())["frames"]


def test_the_site_holds_the_images_the_layers_and_the_truth(site, calib8_dataset):
    frames = truth(calib8_dataset)
    data = page_data(site)
    assert [f["id"] for f in data["frames"]] == [f["id"] for f in frames]
    for frame, record in zip(frames, data["frames"], strict=True):
        assert (site / record["image"]).read_bytes() == \
            (calib8_dataset / frame["image"]).read_bytes()  # copied byte for byte
        for name in ("distance", "normal", "valid"):
            img = cv2.imread(str(site / record["layers"][name]))
            assert img.shape == (480, 640, 3)
        assert cv2.imread(str(site / record["thumb"])).shape[1] == 160
        for target, recorded in zip(frame["targets"], record["targets"], strict=True):
            valid = np.asarray(target["corners_valid"], bool)
            assert recorded["valid"] == valid.sum()
            drawn = [c is not None for c in recorded["corners"]]
            assert drawn == valid.tolist()  # exactly the valid corners, in the target's order
            for c, ok, px in zip(recorded["corners"], valid, target["corners_px"], strict=True):
                if ok:
                    np.testing.assert_allclose(c, px, atol=5e-4)
            assert set(record["reprojected"]) == {"omnisynth"}
            assert record["detection"]["classic"]["board"]["found"] in (True, False)
    assert (site / "legend-distance.png").is_file()
    assert not list(site.parent.glob("*.partial-*"))


def test_the_page_fetches_nothing_from_a_network(site):
    """No URL but the SVG namespace (a name, never fetched) and relative files."""
    for name in ("index.html", "viewer.js", "viewer.css"):
        text = (site / name).read_text()
        urls = set(re.findall(r"(?:https?:)?//[\w.-]+\.\w+[^\s\"')]*", text))
        assert urls <= {"http://www.w3.org/2000/svg"}, (name, urls)
        assert "@import" not in text and "fetch(" not in text and "XMLHttpRequest" not in text


def test_an_existing_folder_is_refused_unless_empty_or_overwrite(calib8_dataset, tmp_path):
    dataset = load_dataset(calib8_dataset)
    out = tmp_path / "site"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(OutputFolderError, match="^--out .*not empty.*--overwrite"):
        build_site(dataset, out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    build_site(dataset, out, overwrite=True)
    assert (out / "index.html").is_file() and not (out / "keep.txt").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    build_site(dataset, empty)  # an empty folder is no one's work
    assert (empty / "index.html").is_file()
    assert not list(tmp_path.glob("*.partial-*"))


def test_the_dataset_is_never_replaced_nor_written_into(calib8_dataset, tmp_path):
    dataset = load_dataset(calib8_dataset)
    before = sorted(p.name for p in calib8_dataset.iterdir())
    for out, message in ((calib8_dataset, "would replace DATASET"),
                         (calib8_dataset.parent, "would replace DATASET"),
                         (calib8_dataset / "site", "inside DATASET")):
        with pytest.raises(OutputFolderError, match=message):
            build_site(dataset, out, overwrite=True)
    assert sorted(p.name for p in calib8_dataset.iterdir()) == before


def test_a_failure_half_way_leaves_no_site(calib8_dataset, tmp_path):
    """The site is staged: an error after some frames leaves neither SITE nor the stage."""
    dataset = load_dataset(calib8_dataset)

    def fail(done, total):
        if done == 3:
            raise RuntimeError("stop")

    with pytest.raises(RuntimeError):
        build_site(dataset, tmp_path / "site", progress=fail)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# the page in headless chromium
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        if os.environ.get("CI"):  # CI's setup installs them: a missing browser is a failure
            pytest.fail(NO_BROWSER)
        pytest.skip(NO_BROWSER)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={WINDOW[0]},{WINDOW[1]}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        driver.execute_cdp_cmd("Network.enable", {})
        driver.execute_cdp_cmd("Network.emulateNetworkConditions", {
            "offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
        yield driver
    finally:
        driver.quit()


def _loaded(driver, element_id: str) -> tuple[bool, int]:
    return tuple(driver.execute_script(
        "var i = document.getElementById(arguments[0]); return [i.complete, i.naturalWidth];",
        element_id))


def test_the_page_in_a_headless_browser(browser, site, calib8_dataset, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    frames = truth(calib8_dataset)
    valid = [sum(sum(t["corners_valid"]) for t in f["targets"]) for f in frames]
    d = browser
    d.get((site / "index.html").as_uri())
    wait = WebDriverWait(d, 20)
    wait.until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-ready"))

    def by_id(name):
        return d.find_element(By.ID, name)

    def state():
        """(frame index, image file, truth dots drawn, their count attribute, the highlighted
        trajectory markers, the selected thumbnail)"""
        return (int(d.find_element(By.TAG_NAME, "body").get_attribute("data-frame")),
                by_id("frame-image").get_attribute("src").rsplit("/", 2)[-2:],
                len(d.find_elements(By.CSS_SELECTOR, "#overlay circle.corner.truth")),
                int(by_id("overlay").get_attribute("data-truth-corners")),
                [g.get_attribute("data-frame") for g in
                 d.find_elements(By.CSS_SELECTOR, "svg.trajectory .cam.selected")],
                [t.get_attribute("data-frame") for t in
                 d.find_elements(By.CSS_SELECTOR, "#strip .thumb.selected")])

    def at(k):
        return (k, ["images", f"{frames[k]['id']}.png"], valid[k], valid[k], [str(k)] * 2,
                [str(k)])

    # the header and the browser
    assert by_id("frame-count").text == "8"
    assert len(d.find_elements(By.CSS_SELECTOR, "#strip .thumb")) == 8
    assert len(d.find_elements(By.CSS_SELECTOR, "svg.trajectory .cam")) == 16  # two views
    assert "unified" in by_id("camera-model").text and by_id("camera-size").text == "640 x 480"
    assert "omnisynth" in by_id("report").text
    assert state() == at(0)

    # the overlay is the truth: dot k at corners_px + 0.5 (OpenCV pixel centres)
    corners = frames[0]["targets"][0]["corners_px"]
    first = next(c for c, ok in zip(corners, frames[0]["targets"][0]["corners_valid"],
                                    strict=True) if ok)
    dot = d.find_element(By.CSS_SELECTOR, "#overlay circle.corner.truth")
    assert abs(float(dot.get_attribute("cx")) - (first[0] + 0.5)) < 1e-3
    assert abs(float(dot.get_attribute("cy")) - (first[1] + 0.5)) < 1e-3
    assert len(d.find_elements(By.CSS_SELECTOR, "#overlay circle.first")) == 1
    assert int(by_id("overlay").get_attribute("data-reprojected-corners")) > 0

    # navigation: keys, buttons, a trajectory marker, the truth toggle
    body = d.find_element(By.TAG_NAME, "body")
    body.send_keys(Keys.ARROW_RIGHT)
    assert state() == at(1)
    assert by_id("frame-index").text == "frame 2 / 8"
    body.send_keys(Keys.END)
    assert state() == at(7)
    body.send_keys(Keys.ARROW_RIGHT)  # stays on the last
    assert state() == at(7)
    body.send_keys(Keys.HOME)
    assert state() == at(0)
    by_id("next").click()
    by_id("next").click()
    assert state() == at(2)
    by_id("prev").click()
    assert state() == at(1)
    d.find_element(By.CSS_SELECTOR, "#trajectory-top .cam[data-frame='4'] circle").click()
    assert state() == at(4)
    by_id("toggle-truth").click()
    assert len(d.find_elements(By.CSS_SELECTOR, "#overlay circle.corner.truth")) == 0
    by_id("toggle-truth").click()
    assert state() == at(4)
    body.send_keys(Keys.HOME, Keys.ARROW_RIGHT)

    # the images shown are loaded, every resource came from file://, no console error
    for name in ("frame-image", "layer-distance", "layer-normal", "layer-valid"):
        wait.until(lambda d, name=name: _loaded(d, name) == (True, 640))
    bar = d.find_element(By.CSS_SELECTOR, "img.colour-bar")
    assert d.execute_script("return arguments[0].naturalWidth", bar) > 0
    requests = [m["params"]["request"]["url"] for m in
                (json.loads(e["message"])["message"] for e in d.get_log("performance"))
                if m["method"] == "Network.requestWillBeSent"]
    assert any(r.endswith("/viewer.js") for r in requests), requests
    assert all(r.startswith("file://") for r in requests), requests
    errors = [e for e in d.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert errors == []

    shot = tmp_path / "viewer.png"
    assert d.save_screenshot(str(shot))
    image = cv2.imread(str(shot))
    assert image.shape[1] == WINDOW[0] and image.shape[0] > 1000
    assert image.std() > 20  # not blank: the page's panels, images and plots
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 1000
    print(f"screenshot: {shot}")
