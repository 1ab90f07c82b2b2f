"""The page in a real browser: headless Chromium (Debian's chromium and chromium-driver)
loads a request file, plans it, and shows the picture and the totals."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from tests.conftest import tiny_request
from tests.servers import ServerProcess

pytestmark = pytest.mark.browser


@pytest.fixture
def browser(tmp_path):
    driver_path = shutil.which("chromedriver")
    chromium = shutil.which("chromium")
    if driver_path is None or chromium is None:
        if os.environ.get("NAHACO_REQUIRE_SERVICES"):
            pytest.fail("chromium and chromium-driver are not installed (Debian's packages; .ci/run installs them)")
        pytest.skip("chromium and chromium-driver are not installed")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service as Driver

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1400,900"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Driver(driver_path), options=options)
    yield driver
    driver.quit()


@pytest.fixture
def server(tmp_path):
    process = ServerProcess({"NAHACO_WARMUP": "false", "NAHACO_MODEL_STORE": str(tmp_path / "none")})
    yield process.base
    process.close()


def test_page_plans_a_request_file_and_shows_picture_and_totals(browser, server, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    body = tiny_request()
    body["agvs"] = [{"id": "A", "capacity": {"items": 2}}, {"id": "B", "capacity": {"items": 2}}]
    path = tmp_path / "request.json"
    path.write_text(json.dumps(body))
    browser.get(server + "/")
    browser.find_element(By.ID, "file").send_keys(str(path))
    WebDriverWait(browser, 10).until(lambda d: d.find_element(By.ID, "request").get_attribute("value"))
    browser.find_element(By.ID, "plan").click()
    WebDriverWait(browser, 30).until(ec.presence_of_element_located((By.CSS_SELECTOR, "#picture svg")))
    routes = browser.find_elements(By.CSS_SELECTOR, "#picture svg path.route")
    assert len(routes) == 2
    cost = float(browser.find_element(By.CSS_SELECTOR, "#totals .total-cost").text)
    svg_cost = float(browser.find_element(By.CSS_SELECTOR, "#picture svg").get_attribute("data-cost"))
    assert cost == pytest.approx(svg_cost, abs=0.005) and cost > 0
    assert browser.find_element(By.CSS_SELECTOR, "#totals .total-routes").text == "2"
    # An error is shown in the API's own words.
    bad = dict(body, depot="nowhere")
    browser.execute_script("document.getElementById('request').value = arguments[0]", json.dumps(bad))
    browser.find_element(By.ID, "plan").click()
    WebDriverWait(browser, 10).until(lambda d: d.find_element(By.ID, "error").is_displayed())
    text = browser.find_element(By.ID, "error").text
    assert "422 unknown_node" in text and "field: depot" in text
