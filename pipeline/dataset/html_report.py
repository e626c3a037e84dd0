"""The HTML report of a shards root: one static page to browse what the dataset is.

``OUT/index.html`` holds everything but the pictures: the summary, the reasons table with
example files, the histograms, the license summary, a gallery of the accepted
hairstyles and the list of rejected files (reason, stage, message). Its CSS and script
are inline: the page loads nothing from the network. The gallery and the list page
through the rows with the page's own script (previous, next, a page number to jump to and
a filter on the rows' text), and the thumbnails (``OUT/thumbs/ID.png``,
front beside side) load lazily, page by page, so 37K hairstyles make a page of a few MB
of JSON, not of pictures.
"""

from __future__ import annotations

import html
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.render import thumbnail
from pipeline.dataset.statistics import collect, format_table, summarize, write_plots
from pipeline.dataset.viewer import HTML as VIEWER_HTML
from pipeline.dataset.viewer import SCRIPT as VIEWER_SCRIPT
from pipeline.dataset.viewer import STYLE as VIEWER_STYLE
from pipeline.dataset.viewer import (
    VIEW_DIR,
    copy_vendor,
    mesh_view_script,
    rejected_view_name,
    view_script,
)
from pipeline.formats.provenance import TERMS_HEADER, terms_summary
from pipeline.run.executor import map_tasks
from pipeline.run.io import atomic_path, read_report, reset_dir
from pipeline.run.layout import metrics_path, shard_files
from pipeline.run.params import ExecutionParams

PAGE = "index.html"
THUMBS = "thumbs"
#: example files listed per reject reason
EXAMPLES = 3


@dataclass(frozen=True)
class ThumbTask:
    shard: str
    row_group: int
    out: str
    #: the folder of the 3D view's files (``view/ID.js``)
    views: str = ""


def thumbs_part(task: ThumbTask) -> list[dict]:
    """Thumbnails of one shard row group; the gallery entries of its hairstyles."""
    pf = schemas.open_parquet(task.shard, schemas.HAIRSTYLE_SCHEMA)
    group = schemas.read_row_group(pf, task.row_group, schemas.HAIRSTYLE_SCHEMA, where=task.shard)
    entries = []
    for h in rec.hairstyles_from_table(group.cast(schemas.HAIRSTYLE_SCHEMA)):
        name = f"{h.ident.hairstyle_id}.png"
        path = Path(task.out) / name
        tmp = atomic_path(path)
        tmp.write_bytes(thumbnail(h))
        tmp.replace(path)
        if task.views:
            view = Path(task.views) / f"{h.ident.hairstyle_id}.js"
            tmp = atomic_path(view)
            tmp.write_text(view_script(h))
            tmp.replace(view)
        entries.append(
            {
                "id": h.ident.hairstyle_id,
                "source": h.ident.source,
                "split": h.split,
                "cards": int(len(h.card_length)),
                "points": int(len(h.points)),
                "license": h.ident.prov.license or "unknown",
                "thumb": f"{THUMBS}/{name}",
            }
        )
    return entries


def _rows_table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


STYLE = """
body{font:14px/1.45 system-ui,sans-serif;margin:0 auto;max-width:1200px;padding:1em;color:#222}
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ddd;padding:3px 8px;
text-align:left;vertical-align:top}th{background:#f4f4f2}pre{background:#f7f7f5;padding:.6em;
overflow-x:auto}#gallery{display:grid;grid-template-columns:repeat(auto-fill,minmax(270px,1fr));
gap:10px}figure{margin:0;border:1px solid #e2e2e0;padding:4px;background:#fff}
figure img{width:256px;height:128px;display:block}figcaption{font-size:12px;color:#555}
.pager{margin:.6em 0}.pager button{margin-right:.4em}.pager input[type=number]{width:5em}
"""

SCRIPT = """
const DATA = JSON.parse(document.getElementById('data').textContent);
// one pager per list: previous / next, a page number to jump to, and a filter on the
// rows' text, so that any row of tens of thousands is a few keystrokes away
function pager(name, rows, perPage, text, draw) {
  let page = 0, shown = rows;
  const info = document.getElementById(name + '-page');
  const jump = document.getElementById(name + '-jump');
  const pages = () => Math.max(1, Math.ceil(shown.length / perPage));
  function show() {
    draw(shown.slice(page * perPage, (page + 1) * perPage));
    info.textContent = 'page ' + (page + 1) + ' of ' + pages() + ' (' + shown.length + ')';
    jump.max = pages(); jump.value = page + 1;
  }
  document.getElementById(name + '-prev').onclick = () => { if (page > 0) { page--; show(); } };
  document.getElementById(name + '-next').onclick = () => {
    if (page < pages() - 1) { page++; show(); }
  };
  jump.onchange = () => {
    page = Math.min(pages(), Math.max(1, Math.floor(Number(jump.value)) || 1)) - 1; show();
  };
  document.getElementById(name + '-filter').oninput = e => {
    const q = e.target.value.toLowerCase();
    shown = q ? rows.filter(r => text(r).toLowerCase().includes(q)) : rows;
    page = 0; show();
  };
  show();
}
pager('gallery', DATA.gallery, DATA.perPage, r => r.id + ' ' + r.source, rows => {
  const grid = document.getElementById('gallery');
  grid.replaceChildren(...rows.map(r => {
    const fig = document.createElement('figure');
    const img = document.createElement('img');
    img.loading = 'lazy'; img.src = r.thumb; img.alt = r.id; img.width = 256; img.height = 128;
    const cap = document.createElement('figcaption');
    cap.textContent = r.id + ' · ' + r.source + ' · ' + r.split + ' · ' + r.cards +
      ' cards · ' + r.points + ' points · ' + r.license;
    fig.append(img, cap);
    fig.onclick = () => openView(r).catch(e => console.error(e.message));
    return fig;
  }));
});
pager('rejected', DATA.rejected, 100, r => r.source + ' ' + r.reason, rows => {
  const body = document.getElementById('rejected-rows');
  body.replaceChildren(...rows.map(r => {
    const tr = document.createElement('tr');
    for (const v of [r.source, r.reason, r.stage, r.message]) {
      const td = document.createElement('td'); td.textContent = v; tr.append(td);
    }
    const td = document.createElement('td');
    if (r.view) {  // its hair as read, in the 3D view
      const b = document.createElement('button'); b.textContent = 'view';
      b.onclick = () => openView(r).catch(e => console.error(e.message));
      td.append(b);
    }
    tr.append(td);
    return tr;
  }));
});
"""

#: hairstyles per gallery page: a screen or two of thumbnails
PER_PAGE = 60


def render_page(
    report: list[dict],
    metrics: dict,
    stats: dict,
    gallery: list[dict],
    *,
    per_page: int = PER_PAGE,
    views: frozenset[str] = frozenset(),
) -> str:
    """The page; ``views``: the rejected files' hairstyle ids that have a 3D view."""
    accepted = [r for r in report if r["status"] == schemas.Status.ACCEPTED]
    rejected = [r for r in report if r["status"] != schemas.Status.ACCEPTED]
    by_reason: dict[str, list[str]] = {}
    for r in rejected:
        by_reason.setdefault(r["reason"], []).append(r["source"])
    reasons = _rows_table(
        ["reason", "files", "examples"],
        [
            [reason, len(files), ", ".join(files[:EXAMPLES])]
            for reason, files in sorted(by_reason.items(), key=lambda kv: -len(kv[1]))
        ],
    )
    shards = metrics["shards"]
    summary = _rows_table(
        ["inputs", "accepted", "rejected", "train", "val", "test", "control points"],
        [[metrics["inputs"], metrics["accepted"], metrics["rejected"], shards["train"],
          shards["val"], shards["test"], shards["control_points"]]],
    )  # fmt: skip
    licenses = _rows_table(TERMS_HEADER, terms_summary(accepted))
    data = {
        "perPage": per_page,
        "gallery": gallery,
        "rejected": [
            {
                **{k: r[k] or "" for k in ("source", "reason", "stage", "message")},
                **(
                    {"view": rejected_view_name(r["hairstyle_id"])}
                    if r["hairstyle_id"] in views
                    else {}
                ),
            }
            for r in rejected
        ],
    }
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    pager = (
        '<div class="pager"><button id="{n}-prev">previous</button>'
        '<button id="{n}-next">next</button><span id="{n}-page"></span> '
        '<label>go to page <input id="{n}-jump" type="number" min="1" value="1"></label> '
        '<label>filter <input id="{n}-filter" type="search"></label></div>'
    )
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>AnimeHair dataset report</title><style>{STYLE}{VIEWER_STYLE}</style></head>
<body>
<h1>AnimeHair dataset report</h1>
<h2 id="summary">Summary</h2>{summary}
<h2 id="reasons">Reject reasons</h2>{reasons}
<h2 id="licenses">Licenses of the accepted hairstyles</h2>{licenses}
<h2 id="gallery-title">Accepted hairstyles</h2>{pager.format(n="gallery")}
<div id="gallery"></div>
<h2 id="stats">Statistics</h2><pre>{html.escape(format_table(stats))}</pre>
<img src="histograms.png" alt="histograms of the shard statistics" width="1080">
<h2 id="rejected-title">Rejected files</h2>{pager.format(n="rejected")}
<table><thead><tr><th>source</th><th>reason</th><th>stage</th><th>message</th><th>hair</th></tr>
</thead>
<tbody id="rejected-rows"></tbody></table>
{VIEWER_HTML}
<script type="application/json" id="data">{payload}</script>
<script>{SCRIPT}{VIEWER_SCRIPT}</script>
</body></html>
"""


#: (hairstyle ids of rejected files) -> the hair of those the data path could read
RejectedMeshes = Callable[[set[str]], Iterable[rec.Components]]


def write_rejected_views(report: list[dict], views: Path, meshes: RejectedMeshes) -> frozenset[str]:
    """A 3D view of every rejected file whose hair ``meshes`` gives; their ids."""
    wanted = {r["hairstyle_id"] for r in report if r["status"] != schemas.Status.ACCEPTED}
    shown = set()
    for comps in meshes(wanted):
        hid = comps.ident.hairstyle_id
        name = rejected_view_name(hid)
        script = mesh_view_script(name, comps.vertices, comps.faces, comps.face_component)
        if script is None:  # no triangles, or too many to load on a click
            continue
        path = views / f"{name}.js"
        tmp = atomic_path(path)
        tmp.write_text(script)
        tmp.replace(path)
        shown.add(hid)
    return frozenset(shown)


def write_report_page(
    root: str | Path,
    out: str | Path,
    execution: ExecutionParams,
    *,
    per_page: int = PER_PAGE,
    rejected_meshes: RejectedMeshes | None = None,
) -> Path:
    """The report of a shards root into ``out`` (emptied first); ``rejected_meshes``
    gives the rejected files' hair for their 3D views."""
    root = Path(root).resolve()
    out = reset_dir(out)
    thumbs = out / THUMBS
    thumbs.mkdir()
    views = out / VIEW_DIR
    views.mkdir()
    copy_vendor(out)
    tasks = [
        ThumbTask(str(shard), g, str(thumbs), str(views))
        for shard in shard_files(root)
        for g in range(pq.ParquetFile(shard).num_row_groups)
    ]
    gallery = [e for part in map_tasks(thumbs_part, tasks, execution=execution, desc="thumbs")
               for e in part]  # fmt: skip
    report = read_report(root)
    shown = (
        frozenset()
        if rejected_meshes is None
        else write_rejected_views(report, views, rejected_meshes)
    )
    metrics = json.loads(metrics_path(root).read_text())
    values = collect(root)
    write_plots(values, out)
    for csv_file in out.glob("hist_*.csv"):  # the page shows the PNG; the CSVs are DVC's
        csv_file.unlink()
    page = out / PAGE
    tmp = atomic_path(page)
    tmp.write_text(
        render_page(
            report, metrics, summarize(values, report), gallery, per_page=per_page, views=shown
        )
    )
    tmp.replace(page)
    return page
