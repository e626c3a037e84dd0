"""The HTML report in a real headless Chromium (Debian's package, driven by Playwright):
it loads with no console error and no request beyond its own folder, the gallery's
thumbnails render page after page, any hairstyle is reached by its page number or by a
filter on its id, and the rejected files are all listed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import schemas
from animehair.cli import main
from benchmarks.readers import CHROMIUM
from benchmarks.readers import CHROMIUM_ARGS as ARGS


def browse(page_file: Path, screenshot: Path | None = None, *, viewport=(1280, 1000)) -> dict:
    """Open the report, walk every gallery page, and tell what the browser saw."""
    from playwright.sync_api import sync_playwright

    seen: dict = {"errors": [], "requests": [], "pages": []}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
        page.on("console", lambda m: seen["errors"].append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: seen["errors"].append(str(e)))
        page.on("request", lambda r: seen["requests"].append(r.url))
        page.goto(page_file.as_uri())
        page.wait_for_load_state("load")
        if screenshot is not None:
            page.screenshot(path=str(screenshot / "report.png"))
        while True:
            imgs = page.locator("#gallery img")
            for i in range(imgs.count()):  # lazy thumbnails load as they come into view
                imgs.nth(i).scroll_into_view_if_needed()
            page.wait_for_function(
                "Array.from(document.querySelectorAll('#gallery img'))"
                ".every(i => i.complete && i.naturalWidth === 256)"
            )
            seen["pages"].append(imgs.count())
            if screenshot is not None and len(seen["pages"]) == 1:
                page.locator("#gallery-title").scroll_into_view_if_needed()
                page.screenshot(path=str(screenshot / "report_gallery.png"))
            label = page.locator("#gallery-page").text_content()
            if label.split(" of ")[0] == "page " + label.split(" of ")[1].split(" ")[0]:
                break
            page.click("#gallery-next")
        seen["rejected_rows"] = page.locator("#rejected-rows tr").count()
        seen["rejected_label"] = page.locator("#rejected-page").text_content()
        browser.close()
    return seen


#: gallery rows per page in these tests: a handful, so that the small corpus pages
PER_PAGE = 4


@pytest.fixture(scope="module")
def report(built, corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    args = ["report", str(built), "--out", str(out), "--workers", "-1", "--input-dir", str(corpus)]
    assert main([*args, "--per-page", str(PER_PAGE)]) == 0
    return out


def test_the_report_is_one_page_of_its_own(report):
    page = (report / "index.html").read_text()
    assert "http://" not in page and "https://" not in page.replace("https://vrm.dev", "")
    assert "<script src" not in page and "<link" not in page
    for section in ("summary", "reasons", "licenses", "gallery-title", "stats", "rejected-title"):
        assert f'id="{section}"' in page


def test_the_report_renders_in_chromium(report, built, tmp_path):
    seen = browse(report / "index.html", tmp_path)
    assert seen["errors"] == []
    assert all(u.startswith("file://") for u in seen["requests"]), seen["requests"]
    n_accepted = json.loads((built / "metrics.json").read_text())["accepted"]
    assert sum(seen["pages"]) == n_accepted
    assert len(seen["pages"]) == math.ceil(n_accepted / PER_PAGE) >= 3
    assert set(seen["pages"][:-1]) == {PER_PAGE}
    rows = schemas.read_table(built / "report.parquet", schemas.REPORT_SCHEMA).to_pylist()
    n_rejected = sum(r["status"] == "rejected" for r in rows)
    assert seen["rejected_rows"] == min(n_rejected, 100)
    assert seen["rejected_label"].endswith(f"({n_rejected})")
    assert (tmp_path / "report.png").stat().st_size > 10_000
    assert len(list((report / "thumbs").glob("*.png"))) == n_accepted


def test_any_hairstyle_is_reached_by_page_number_or_filter(report, built):
    from playwright.sync_api import sync_playwright

    ids = [r["id"] for r in json.loads(_payload(report))["gallery"]]
    last = math.ceil(len(ids) / PER_PAGE)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page()
        page.goto((report / "index.html").as_uri())
        captions = page.locator("#gallery figcaption")
        page.fill("#gallery-jump", str(last))
        page.dispatch_event("#gallery-jump", "change")
        assert page.locator("#gallery-page").text_content().startswith(f"page {last} of {last}")
        assert [c.split(" · ")[0] for c in captions.all_text_contents()] == ids[
            (last - 1) * PER_PAGE :
        ]
        page.fill("#gallery-filter", ids[5])
        assert [c.split(" · ")[0] for c in captions.all_text_contents()] == [ids[5]]
        assert page.locator("#gallery-page").text_content() == "page 1 of 1 (1)"
        page.fill("#gallery-filter", "no such hairstyle")
        assert captions.count() == 0
        page.fill("#gallery-filter", "")
        assert captions.count() == PER_PAGE
        browser.close()


def _payload(report: Path) -> str:
    page = (report / "index.html").read_text()
    start = page.index('<script type="application/json" id="data">') + len(
        '<script type="application/json" id="data">'
    )
    return page[start : page.index("</script>", start)].replace("<\\/", "</")


def _canvas_pixels(page) -> np.ndarray:
    import io

    from PIL import Image

    png = page.locator("#viewer-canvas canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_a_hairstyle_opens_in_3d_and_turns(report):
    """A click opens the hairstyle in the viewer (its files load only then); the canvas
    shows the cards in colour, and a drag turns them."""
    from playwright.sync_api import sync_playwright

    first = json.loads(_payload(report))["gallery"][0]
    assert (report / "view" / f"{first['id']}.js").stat().st_size > 1000
    assert (report / "vendor" / "LICENSE").read_text().startswith("The MIT License")
    seen: dict = {"errors": [], "requests": []}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.on("console", lambda m: seen["errors"].append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: seen["errors"].append(str(e)))
        page.on("request", lambda r: seen["requests"].append(r.url))
        page.goto((report / "index.html").as_uri())
        page.wait_for_load_state("load")
        assert not any("/view/" in u or "three" in u for u in seen["requests"])
        page.locator("#gallery figure").first.click()
        page.wait_for_selector("#viewer.open #viewer-canvas canvas")
        page.wait_for_timeout(300)
        info = page.locator("#viewer-info").text_content()
        assert first["id"] in info and f"{first['cards']} cards" in info
        assert first["source"] in info and first["license"] in info
        before = _canvas_pixels(page)
        background = np.array([0xF4, 0xF4, 0xF2])
        drawn = (np.abs(before - background).sum(-1) > 30).mean()
        assert drawn > 0.01, drawn  # the hair covers part of the canvas
        assert len({tuple(c) for c in before[::7, ::7].reshape(-1, 3)}) > 20  # many colours
        box = page.locator("#viewer-canvas canvas").bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 200, y + 30, steps=10)
        page.mouse.up()
        page.wait_for_timeout(200)
        after = _canvas_pixels(page)
        assert (np.abs(after - before).sum(-1) > 30).mean() > 0.01  # it turned
        page.click("#viewer-close")
        assert not page.locator("#viewer").is_visible()
        browser.close()
    assert seen["errors"] == []
    assert all(u.startswith("file://") for u in seen["requests"]), seen["requests"]


#: the stages before the split: a file they reject has no hair the data path read whole
BEFORE_SPLIT = {"extract", "merge", "split"}
#: reasons that leave no hair to show
UNSHOWN = {"unreadable", "no_hair", "invalid_geometry"}


def test_a_rejected_files_hair_opens_in_3d_with_its_reason(report, built):
    """Every rejected file read up to its components has a view of its hair as read (a
    duplicate too, whatever stage found it), an unreadable one has none, and its row
    opens it with the reason beside it."""
    from playwright.sync_api import sync_playwright

    rejected = json.loads(_payload(report))["rejected"]
    rows = schemas.read_table(built / "report.parquet", schemas.REPORT_SCHEMA).to_pylist()
    stage_of = {r["source"]: r["stage"] for r in rows}
    viewed = [r for r in rejected if "view" in r]
    assert not any(r["reason"] in UNSHOWN for r in viewed)
    assert all("view" in r for r in rejected if stage_of[r["source"]] not in BEFORE_SPLIT)
    assert any(r["reason"] == "duplicate" for r in viewed)
    first = next(r for r in viewed if r["reason"] != "duplicate")
    errors: list = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto((report / "index.html").as_uri())
        page.fill("#rejected-filter", first["source"])
        page.locator("#rejected-rows button").first.click()
        page.wait_for_selector("#viewer.open #viewer-canvas canvas")
        page.wait_for_timeout(300)
        info = page.locator("#viewer-info").text_content()
        assert f"rejected: {first['reason']}" in info and first["source"] in info
        assert "components" in info
        pixels = _canvas_pixels(page)
        assert (np.abs(pixels - np.array([0xF4, 0xF4, 0xF2])).sum(-1) > 30).mean() > 0.01
        browser.close()
    assert errors == []
