"""The report's 3D view: one hairstyle's mesh, turned and zoomed in the browser.

A click on a gallery entry loads three files, and only then: three.js and its orbit
controls (``three@0.147.0`` from npm, pinned in ``package-lock.json`` and installed by
``make install``: the last release with a build that runs from ``file://`` without a
server; MIT, its licence copied beside them) and ``view/ID.js``, the
hairstyle's card rings as the data path rebuilds them (``build_mesh``: the same mesh as
the thumbnails and ``animehair mesh``), 16-bit positions in base64 from which the page
joins the triangles, one colour per card as in the thumbnails. A rejected file's view is
its hair as the data path read it (the welded triangles, one colour per watertight
component), where it was read and is at most :data:`MAX_VIEW_FACES` triangles. The
page's first screen loads none of it.
"""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import numpy as np

from pipeline.dataset import records as rec
from pipeline.dataset.export import hairstyle_mesh
from pipeline.dataset.render import card_colors
from pipeline.run.errors import UserError

VIEW_DIR = "view"
VENDOR_DIR = "vendor"
#: where ``npm ci`` puts three.js: the project's node_modules
THREE = Path(__file__).resolve().parents[2] / "node_modules" / "three"
#: the files the page loads (and the licence), by their name in the report's vendor/
THREE_FILES = {
    "three.min.js": "build/three.min.js",
    "OrbitControls.js": "examples/js/controls/OrbitControls.js",
    "LICENSE": "LICENSE",
}
#: positions are stored as round(x * QUANTUM) in int16: 1/60000 of the unit box
QUANTUM = 60000.0
#: the largest rejected mesh given a view: 14 bytes of base64 per triangle and a vertex,
#: a few MB at most to load on a click (real VRoid hair: 7K-50K triangles)
MAX_VIEW_FACES = 200_000


def view_script(h: rec.Hairstyle) -> str:
    """``view/ID.js``: calls ``animehairView(id, data)`` (a script, not JSON: a page
    opened from ``file://`` may not fetch files, but it may load scripts)."""
    mesh = hairstyle_mesh(h)
    n_cards = len(h.card_length)
    colors = (card_colors(n_cards) * 255).round().astype(int)
    # the triangles follow from the rings (the page rebuilds them): a ring of 4 vertices
    # per point, or 1 where a card ends in an apex (width and thickness 0)
    ends = np.cumsum(h.card_length) - 1
    starts = ends - h.card_length + 1
    flat = (h.width <= 0) & (h.thickness <= 0)
    data = {
        "v": base64.b64encode(
            np.clip(np.round(mesh.vertices * QUANTUM), -32767, 32767).astype("<i2").tobytes()
        ).decode(),
        "q": QUANTUM,
        "lengths": h.card_length.tolist(),
        "apex": [[bool(flat[a] and n > 1), bool(flat[b] and n > 1)]
                 for a, b, n in zip(starts, ends, h.card_length, strict=True)],
        "colors": ["#" + "".join(f"{int(x):02x}" for x in c) for c in colors],
    }  # fmt: skip
    return f"animehairView({json.dumps(h.ident.hairstyle_id)},{json.dumps(data)});\n"


def rejected_view_name(hairstyle_id: str) -> str:
    """The view of a rejected file (a duplicate has its accepted copy's id)."""
    return f"rejected-{hairstyle_id}"


def mesh_view_script(
    name: str, vertices: np.ndarray, faces: np.ndarray, face_component: np.ndarray
) -> str | None:
    """``view/NAME.js`` of a triangle mesh, faces grouped and coloured by component (a
    rejected file's hair); None above :data:`MAX_VIEW_FACES` triangles. Positions are
    scaled to fill int16 (an outlier's hair reaches beyond the unit box)."""
    if len(faces) == 0 or len(faces) > MAX_VIEW_FACES:
        return None
    order = np.argsort(face_component, kind="stable")
    _, groups = np.unique(face_component[order], return_counts=True)
    reach = float(np.abs(vertices).max()) if len(vertices) else 1.0
    q = 32767.0 / max(reach, 1e-9)
    colors = (card_colors(len(groups)) * 255).round().astype(int)
    data = {
        "v": base64.b64encode(np.round(vertices * q).astype("<i2").tobytes()).decode(),
        "q": q,
        "f": base64.b64encode(faces[order].astype("<u4").tobytes()).decode(),
        "groups": groups.tolist(),
        "colors": ["#" + "".join(f"{int(x):02x}" for x in c) for c in colors],
    }
    return f"animehairView({json.dumps(name)},{json.dumps(data)});\n"


def copy_vendor(out: Path) -> None:
    """three.js, its orbit controls and their licence into ``out/vendor``."""
    if not (THREE / THREE_FILES["three.min.js"]).is_file():
        raise UserError(f"the report's 3D view needs three.js in {THREE}: run `make install`")
    dst = out / VENDOR_DIR
    dst.mkdir(exist_ok=True)
    for name, src in THREE_FILES.items():
        shutil.copyfile(THREE / src, dst / name)


STYLE = """
#viewer{position:fixed;inset:0;background:rgba(20,20,20,.85);display:none;z-index:9}
#viewer.open{display:flex}#viewer-canvas{flex:1;min-width:0}#viewer-side{width:260px;
background:#fff;padding:1em;overflow:auto}#viewer-side button{margin-bottom:1em}
figure{cursor:pointer}
"""

HTML = """
<div id="viewer" role="dialog" aria-label="3D view"><div id="viewer-canvas"></div>
<div id="viewer-side"><button id="viewer-close">close</button><div id="viewer-info"></div>
<p>drag to turn, wheel to zoom, right-drag to move</p></div></div>
"""

SCRIPT = """
// the 3D view: three.js and the hairstyle's file load on the first click, not before
const viewer = {three: null, renderer: null, scene: null, camera: null, controls: null};
function loadScript(src) {
  return new Promise((ok, fail) => {
    const s = document.createElement('script');
    s.src = src; s.onload = ok; s.onerror = () => fail(new Error('cannot load ' + src));
    document.head.append(s);
  });
}
function bytes(b64) { return Uint8Array.from(atob(b64), c => c.charCodeAt(0)).buffer; }
const pending = {};
window.animehairView = (id, data) => { if (pending[id]) pending[id](data); };
// the triangles of a hairstyle's rings: 4 vertices a ring, 1 at an apex end
function ringFaces(data) {
  const faces = [], card = [];
  let v = 0;  // the first vertex of the current ring
  data.lengths.forEach((n, c) => {
    const size = j => (j === 0 && data.apex[c][0]) || (j === n - 1 && data.apex[c][1]) ? 1 : 4;
    const tri = (a, b, d) => { faces.push(a, b, d); card.push(c); };
    if (size(0) === 4) { tri(v, v + 1, v + 2); tri(v, v + 2, v + 3); }  // a flat end
    for (let j = 0; j + 1 < n; j++) {
      const a = v, b = v + size(j);
      for (let m = 0; m < 4; m++) {
        const m1 = (m + 1) % 4;
        if (size(j) === 1) tri(a, b + m1, b + m);
        else if (size(j + 1) === 1) tri(a + m, a + m1, b);
        else { tri(a + m, a + m1, b + m1); tri(a + m, b + m1, b + m); }
      }
      v = b;
    }
    if (size(n - 1) === 4) { tri(v, v + 2, v + 1); tri(v, v + 3, v + 2); }
    v += size(n - 1);
  });
  return [faces, card];
}
// a rejected file's triangles as they are, grouped by component
function meshFaces(data) {
  const faces = new Uint32Array(bytes(data.f)), card = [];
  data.groups.forEach((n, c) => { for (let i = 0; i < n; i++) card.push(c); });
  return [faces, card];
}
async function openView(row) {
  if (!viewer.three) {
    await loadScript('vendor/three.min.js');
    await loadScript('vendor/OrbitControls.js');
    viewer.three = window.THREE;
  }
  const data = await new Promise((ok, fail) => {
    const key = row.view || row.id;  // a rejected file's view has its own name
    pending[key] = ok; loadScript('view/' + key + '.js').catch(fail);
  });
  const T = viewer.three, box = document.getElementById('viewer-canvas');
  document.getElementById('viewer').classList.add('open');
  if (!viewer.renderer) {
    viewer.renderer = new T.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
    box.append(viewer.renderer.domElement);
    viewer.camera = new T.PerspectiveCamera(35, 1, 0.01, 10);
    viewer.controls = new T.OrbitControls(viewer.camera, viewer.renderer.domElement);
    viewer.controls.addEventListener('change', () => draw());
  }
  viewer.renderer.setSize(box.clientWidth, box.clientHeight);
  viewer.camera.aspect = box.clientWidth / box.clientHeight;
  viewer.camera.updateProjectionMatrix();
  const q = new Int16Array(bytes(data.v));
  const [faces, card] = data.f ? meshFaces(data) : ringFaces(data);
  // one unshared copy of each triangle's corners: flat colours per card
  const pos = new Float32Array(faces.length * 3), col = new Float32Array(faces.length * 3);
  const rgb = data.colors.map(c => new T.Color(c));
  for (let i = 0; i < faces.length; i++) {
    const w = faces[i], c = rgb[card[Math.floor(i / 3)]];
    for (let d = 0; d < 3; d++) pos[3 * i + d] = q[3 * w + d] / data.q;
    col[3 * i] = c.r; col[3 * i + 1] = c.g; col[3 * i + 2] = c.b;
  }
  const geom = new T.BufferGeometry();
  geom.setAttribute('position', new T.BufferAttribute(pos, 3));
  geom.setAttribute('color', new T.BufferAttribute(col, 3));
  geom.computeVertexNormals();
  geom.computeBoundingSphere();
  const mat = new T.MeshLambertMaterial({vertexColors: true, side: T.DoubleSide});
  viewer.scene = new T.Scene();
  viewer.scene.background = new T.Color('#f4f4f2');
  viewer.scene.add(new T.Mesh(geom, mat), new T.AmbientLight(0xffffff, 0.55));
  const sun = new T.DirectionalLight(0xffffff, 0.7);
  sun.position.set(1, 2, 3); viewer.scene.add(sun);
  const s = geom.boundingSphere;
  viewer.controls.target.copy(s.center);
  viewer.camera.position.set(s.center.x, s.center.y, s.center.z + 3.2 * s.radius);
  viewer.controls.update();
  const info = row.reason ? [
    'rejected: ' + row.reason + ' (stage ' + row.stage + ')', row.message,
    'source: ' + row.source,
    data.groups.length + ' components, ' + card.length + ' triangles as read',
  ] : [
    row.id, row.cards + ' cards', row.points + ' control points', 'source: ' + row.source,
    'split: ' + row.split, 'licence: ' + row.license,
  ];
  document.getElementById('viewer-info').replaceChildren(...info.map(t => {
    const p = document.createElement('p'); p.textContent = t; return p;
  }));
  draw();
}
function draw() { if (viewer.scene) viewer.renderer.render(viewer.scene, viewer.camera); }
document.getElementById('viewer-close').onclick = () => {
  document.getElementById('viewer').classList.remove('open');
};
"""
