"""The report as a person sees it: headless Chromium opens every page from disk, offline.

Requests to anything but file:// and data: are blocked through the DevTools protocol, and the
performance log must show that none was even attempted; the browser console must hold no error;
every figure must have a size on screen, no page may scroll sideways, and each page's
screenshot must not be blank.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not (CHROMIUM.exists() and CHROMEDRIVER.exists()),
        reason="needs Debian's chromium and chromium-driver "
        "(apt-get install -y chromium chromium-driver; .ci/run does)",
    ),
]


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    """A headless Chromium with the network blocked and browser + performance logs on."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-quic",
        "--disable-default-apps",
        "--disable-extensions",
        "--window-size=1366,900",
        f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}",
    ):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        driver.execute_cdp_cmd("Network.enable", {})
        driver.execute_cdp_cmd(
            "Network.setBlockedURLs",
            {"urls": ["http://*", "https://*", "ws://*", "wss://*", "ftp://*"]},
        )
        yield driver
    finally:
        driver.quit()


def requested_urls(driver: object) -> list[str]:
    """URLs of every request the page made since the last call (from the performance log).

    Requests of the browser's own pages (a chrome:// document: the new-tab page that Chromium
    may still be loading in the background) are not the report's and are left out."""
    urls = []
    for entry in driver.get_log("performance"):  # type: ignore[attr-defined]
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            if str(msg["params"].get("documentURL", "")).startswith("chrome://"):
                continue
            urls.append(msg["params"]["request"]["url"])
    return urls


def png_distinct_bytes(png: bytes) -> int:
    """Distinct byte values in a PNG's decompressed image data (a blank page has very few)."""
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat = 8, b""
    while pos < len(png):
        (length,) = struct.unpack(">I", png[pos : pos + 4])
        kind = png[pos + 4 : pos + 8]
        if kind == b"IDAT":
            idat += png[pos + 8 : pos + 8 + length]
        pos += 12 + length
    return len(set(zlib.decompress(idat)))


def test_every_page_opens_offline_without_errors(
    browser: object, report_dir: Path, tmp_path: Path
) -> None:
    d = browser
    pages = sorted(report_dir.glob("*.html"))
    assert len(pages) > 10
    requested_urls(d)  # drop what the blank start page logged
    for page in pages:
        d.get(page.as_uri())  # type: ignore[attr-defined]
        title = d.title  # type: ignore[attr-defined]
        assert title.endswith("- sitcost"), page.name
        urls = requested_urls(d)
        assert page.as_uri() in urls
        outside = [u for u in urls if not u.startswith(("file://", "data:"))]
        assert not outside, (page.name, outside)
        errors = [
            e
            for e in d.get_log("browser")  # type: ignore[attr-defined]
            if e["level"] == "SEVERE"
        ]
        assert not errors, (page.name, errors)
        sizes = d.execute_script(  # type: ignore[attr-defined]
            "return Array.from(document.querySelectorAll('svg'))"
            ".map(s => { const r = s.getBoundingClientRect(); return [r.width, r.height]; });"
        )
        assert all(w > 50 and h > 50 for w, h in sizes), (page.name, sizes)
        # the page never scrolls sideways: a table wider than the window scrolls in its box
        width = d.execute_script(  # type: ignore[attr-defined]
            "return [document.documentElement.scrollWidth, window.innerWidth];"
        )
        assert width[0] <= width[1], (page.name, width)
        if page.name in (
            "costs.html",
            "day.html",
            "arc-12.html",
            "index.html",
            "trace-default-0000.html",
        ):
            png = d.get_screenshot_as_png()  # type: ignore[attr-defined]
            (tmp_path / f"{page.name}.png").write_bytes(png)
            assert png_distinct_bytes(png) > 32, page.name
    figures = {p.name for p in pages if "<svg" in p.read_text()}
    assert {"costs.html", "day.html", "routes.html", "weights.html", "arc-12.html"} <= figures
    assert "trace-default-0000.html" in figures  # the trace viewer


def test_a_blocked_request_would_be_seen(browser: object, tmp_path: Path) -> None:
    # the checks above are only worth something if an outside request shows in the log and
    # its failure in the console
    page = tmp_path / "probe.html"
    page.write_text(
        '<!DOCTYPE html><html><head><link rel="icon" href="data:,"></head><body>'
        '<img src="http://192.0.2.1/x.png"><img src="missing.png"></body></html>'
    )
    requested_urls(browser)
    browser.get(page.as_uri())  # type: ignore[attr-defined]
    assert "http://192.0.2.1/x.png" in requested_urls(browser)
    logged = browser.get_log("browser")  # type: ignore[attr-defined]
    assert any(e["level"] == "SEVERE" and "missing.png" in e["message"] for e in logged), logged
