"""The HTML report's first screen at 16,000 hairstyles, and its 3D view, in headless Chromium.

    python -m benchmarks.report [--n 16000] [--base 60]

Builds ``--base`` generated characters (cached under .bench/) and writes their report.
Then a page of ``--n`` gallery entries: the built hairstyles' entries repeated under new
ids, their thumbnails hard-linked under the new names and their 3D views shared (each
entry names the view file it opens), the rejected rows repeated in the same proportion.
What the first screen costs (the page's JSON, the thumbnails in view) grows with the
entries, while the geometry loads on a click only: so the large page measures what a
16,000-hairstyle report's first screen costs without building 16,000 hairstyles
(``benchmarks.scale`` builds them).

For the small and the large page, the median of ``--runs``: seconds to the first screen
(the page loaded and the thumbnails in view decoded) and from a click on the first
hairstyle to its drawn view; the ratios large / small. The last line is JSON.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import time
from pathlib import Path

from animehair.build import build, source_meshes
from benchmarks.common import CACHE, corpus, parser, source_version
from benchmarks.readers import CHROMIUM, CHROMIUM_ARGS, report_first_screen
from pipeline.dataset.html_report import PAGE, THUMBS, write_report_page
from pipeline.run.io import read_report
from pipeline.run.params import default_params

DATA_OPEN = '<script type="application/json" id="data">'


def payload(page: str) -> tuple[int, int, dict]:
    start = page.index(DATA_OPEN) + len(DATA_OPEN)
    end = page.index("</script>", start)
    return start, end, json.loads(page[start:end].replace("<\\/", "</"))


def scaled_page(small: Path, big: Path, n: int) -> None:
    """``big``: the report in ``small`` with ``n`` gallery entries (see the module doc)."""
    shutil.rmtree(big, ignore_errors=True)
    shutil.copytree(small, big, ignore=shutil.ignore_patterns(THUMBS, PAGE))
    (big / THUMBS).mkdir()
    text = (small / PAGE).read_text()
    start, end, data = payload(text)
    base, rejected = data["gallery"], data["rejected"]
    gallery, extra = [], []
    for i in range(n):
        entry = dict(base[i % len(base)])
        new = f"{entry['id']}-{i // len(base)}"
        os.link(small / entry["thumb"], big / THUMBS / f"{new}.png")
        gallery.append({**entry, "id": new, "thumb": f"{THUMBS}/{new}.png", "view": entry["id"]})
    for i in range(round(len(rejected) * n / len(base))):
        row = dict(rejected[i % len(rejected)])
        extra.append({**row, "source": f"{i // len(rejected)}/{row['source']}"})
    data = {**data, "gallery": gallery, "rejected": extra}
    body = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    (big / PAGE).write_text(text[:start] + body + text[end:])


def open_view_s(page_file: Path) -> float:
    """Seconds from a click on the first gallery entry to its drawn 3D view."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 1000})
        page.goto(page_file.as_uri(), wait_until="load")
        t0 = time.perf_counter()
        page.locator("#gallery figure").first.click()
        page.wait_for_selector("#viewer.open #viewer-canvas canvas")
        page.wait_for_function("document.getElementById('viewer-info').textContent.length > 0")
        seconds = time.perf_counter() - t0
        browser.close()
    return seconds


def measure(page_file: Path, runs: int) -> dict:
    first = [report_first_screen(page_file) for _ in range(runs)]
    return {
        "hairstyles": first[0]["report_gallery"],
        "page_mb": round(page_file.stat().st_size / 2**20, 2),
        "first_screen_s": round(statistics.median(r["report_first_screen_s"] for r in first), 3),
        "last_page_reached": all(r["report_last_page_reached"] for r in first),
        "open_view_s": round(statistics.median(open_view_s(page_file) for _ in range(runs)), 3),
    }


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=16_000)
    ap.add_argument("--base", type=int, default=60, help="characters built and repeated")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    root = corpus(args.base, seed=5)
    params = default_params()
    data = CACHE / f"report-n{args.base}-{source_version('schemas', 'pipeline', 'stages')}"
    if not (data / "DONE").exists():
        shutil.rmtree(data, ignore_errors=True)
        build(root, data, params, pointclouds=False)
        (data / "DONE").write_text("ok\n")
    small, big = CACHE / "report-small", CACHE / "report-big"
    meshes = source_meshes(root, params, read_report(data))
    write_report_page(data, small, params.execution, rejected_meshes=meshes)
    scaled_page(small, big, args.n)
    result = {"small": measure(small / PAGE, args.runs), "large": measure(big / PAGE, args.runs)}
    for key in ("first_screen_s", "open_view_s"):
        result[f"{key}_ratio"] = round(result["large"][key] / result["small"][key], 2)
    for name in ("small", "large"):
        r = result[name]
        print(  # noqa: T201
            f"{name}: {r['hairstyles']} hairstyles, page {r['page_mb']} MB, first screen "
            f"{r['first_screen_s']:.3f} s, 3D view {r['open_view_s']:.3f} s after the click"
        )
    print(json.dumps(result))  # noqa: T201


if __name__ == "__main__":
    main()
