"""Preview renders of hair meshes: flat-shaded, one colour per card, painter's algorithm."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.geometry.arrays import card_offsets
from pipeline.run.io import atomic_path

#: view name -> (right axis, up axis, towards-viewer axis) as signed axis vectors
VIEWS = {
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "back": (np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])),
}
LIGHT = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])


def save_figure(fig, out: Path, dpi: int) -> Path:
    """Write a figure atomically (a temporary file, then a rename) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(out)
    fig.savefig(tmp, dpi=dpi, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    tmp.replace(out)
    return out


def card_colors(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) distinct-ish colours, one per card."""
    import matplotlib

    rng = np.random.default_rng(seed)
    cmap = matplotlib.colormaps["tab20"]
    return np.array([cmap(i % 20)[:3] for i in rng.permutation(max(n, 1))])[:n]


def draw_mesh(ax, vertices, faces, face_group, *, view: str, colors=None, title: str | None = None):
    """Draw triangles on a matplotlib axis, seen from ``view``."""
    from matplotlib.collections import PolyCollection

    right, up, toward = VIEWS[view]
    tri = vertices[faces]  # (f, 3, 3)
    xy = np.stack([tri @ right, tri @ up], axis=-1)
    depth = (tri @ toward).mean(1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-18)
    facing = normal @ toward
    # a light fixed to the camera, so every view is lit from the front
    cam_light = LIGHT[0] * right + LIGHT[1] * up + LIGHT[2] * toward
    shade = 0.35 + 0.65 * np.abs(normal @ cam_light)
    groups = np.asarray(face_group)
    colors = card_colors(int(groups.max()) + 1 if len(groups) else 1) if colors is None else colors
    rgb = colors[groups] * shade[:, None] * np.where(facing < 0, 0.8, 1.0)[:, None]
    order = np.argsort(depth, kind="stable")
    ax.add_collection(
        PolyCollection(xy[order], facecolors=np.clip(rgb[order], 0, 1), edgecolors="none")
    )
    if len(xy):
        # a square window around the data, so every panel keeps its proportions
        lo, hi = xy.reshape(-1, 2).min(0), xy.reshape(-1, 2).max(0)
        mid, half = (lo + hi) / 2, 0.55 * max(float((hi - lo).max()), 1e-6)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def render_sheet(
    meshes: Sequence[tuple],
    out: str | Path,
    *,
    views: Sequence[str] = ("front", "side", "top"),
    dpi: int = 110,
    by_column: bool = False,
) -> Path:
    """A grid of renders: one row per mesh ``(label, vertices, faces, face_group[, colors])``,
    one column per view (``by_column``: one column per mesh, one row per view). Written
    atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    shape = (len(views), len(meshes)) if by_column else (len(meshes), len(views))
    fig, axes = plt.subplots(*shape, figsize=(3.0 * shape[1], 3.0 * shape[0]), squeeze=False)
    for row, (label, v, f, g, *colors) in enumerate(meshes):
        for col, view in enumerate(views):
            draw_mesh(
                axes[(col, row) if by_column else (row, col)],
                v,
                f,
                g,
                view=view,
                colors=colors[0] if colors else None,
                title=f"{label} - {view}",
            )
    return save_figure(fig, out, dpi)


#: colour of the head drawn for scale in previews
HEAD_COLOR = (0.78, 0.74, 0.7)


def render_characters(
    rows: Sequence[tuple], out: str | Path, *, by_column: bool = False, dpi: int = 110
) -> Path:
    """Hair meshes with a grey head for scale: rows of ``(label, vertices, faces,
    face_group, (head_center (3,), head_radius))``; each group its own colour
    (``by_column``: one column per mesh)."""
    import trimesh

    sheet = []
    for label, verts, faces, group, (center, radius) in rows:
        head = trimesh.creation.icosphere(subdivisions=3, radius=radius)
        n = int(group.max()) + 1 if len(group) else 0
        colors = np.vstack([card_colors(n), [HEAD_COLOR]])
        v = np.vstack([verts, head.vertices + center])
        f = np.vstack([faces, head.faces + len(verts)])
        g = np.concatenate([group, np.full(len(head.faces), n)])
        sheet.append((label, v, f, g, colors))
    return render_sheet(sheet, out, by_column=by_column, dpi=dpi)


def render_grid(rows: Sequence[Sequence[tuple | None]], out: str | Path, *, dpi: int = 80) -> Path:
    """A grid of renders: each cell ``(label, vertices, faces, face_group, view)`` or None
    (left blank). Written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    n_cols = max(len(r) for r in rows)
    fig, axes = plt.subplots(
        len(rows), n_cols, figsize=(2.6 * n_cols, 2.6 * len(rows)), squeeze=False
    )
    for r, row in enumerate(rows):
        for c in range(n_cols):
            ax = axes[r, c]
            cell = row[c] if c < len(row) else None
            if cell is None or len(cell[2]) == 0:
                ax.axis("off")
                if cell is not None:
                    ax.set_title(f"{cell[0]} (empty)", fontsize=7)
                continue
            label, v, f, g, view = cell
            draw_mesh(ax, v, f, g, view=view, title=label)
    return save_figure(fig, out, dpi)


def render_roots(rows: Sequence[tuple], out: str | Path, *, dpi: int = 70) -> Path:
    """Where cards start, seen from above: one column per hairstyle, ``(label, cloud,
    [(name, points, card_length), ...])``, one row per hairstyle drawn, each card's root
    coloured by its place in the sequence over the cloud in grey. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_rows = max(len(r[2]) for r in rows)
    fig, axes = plt.subplots(
        n_rows, len(rows), figsize=(3.0 * len(rows), 3.0 * n_rows), squeeze=False
    )
    for c, (label, cloud, drawn) in enumerate(rows):
        for r in range(n_rows):
            ax = axes[r, c]
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            ax.set_xlabel("x", fontsize=6)
            ax.set_ylabel("z (toward the face)", fontsize=6)
            ax.scatter(cloud[::4, 0], cloud[::4, 2], s=0.5, c="0.85")
            if r >= len(drawn):
                continue
            name, points, card_length = drawn[r]
            roots = points[card_offsets(card_length)] if len(card_length) else np.zeros((0, 3))
            ax.plot(roots[:, 0], roots[:, 2], lw=0.4, c="k")
            ax.scatter(roots[:, 0], roots[:, 2], c=np.arange(len(roots)), cmap="viridis", s=8)
            ax.set_title(
                f"{label}: {name} ({len(roots)} roots)"
                if r == 0
                else f"{name} ({len(roots)} roots)",
                fontsize=7,
            )
    return save_figure(fig, Path(out), dpi)


#: thumbnail views: (label, horizontal axis, vertical axis, depth axis toward the viewer)
THUMB_VIEWS = (("front", 0, 1, 2), ("side", 2, 1, 0))


def thumbnail(h, size: int = 128) -> bytes:
    """A PNG of one hairstyle, front beside side: each card a polyline of its control
    points, as wide as the card, in its own colour, far cards first. Fast (PIL) and
    deterministic; ``h`` is a :class:`pipeline.dataset.records.Hairstyle`."""
    import io

    from PIL import Image, ImageDraw

    from pipeline.geometry.arrays import card_offsets

    img = Image.new("RGB", (size * len(THUMB_VIEWS), size), (250, 250, 248))
    draw = ImageDraw.Draw(img)
    pts, lengths = np.asarray(h.points), np.asarray(h.card_length)
    if len(pts) == 0:
        return _png(img, io)
    lo, hi = pts.min(0), pts.max(0)
    centre, half = (lo + hi) / 2, 0.55 * max(float((hi - lo).max()), 1e-6)
    scale = size / (2 * half)
    colours = (card_colors(len(lengths)) * 255).astype(int)
    starts = card_offsets(lengths)
    for v, (_, ax_h, ax_v, ax_d) in enumerate(THUMB_VIEWS):
        depth = np.array(
            [pts[s : s + n, ax_d].mean() for s, n in zip(starts, lengths, strict=True)]
        )
        for c in np.argsort(depth, kind="stable"):
            seg = pts[starts[c] : starts[c] + lengths[c]]
            xs = v * size + (seg[:, ax_h] - centre[ax_h]) * scale + size / 2
            if ax_h == 2:  # the side view looks along +x: z runs right to left
                xs = v * size + size / 2 - (seg[:, ax_h] - centre[ax_h]) * scale
            ys = size / 2 - (seg[:, ax_v] - centre[ax_v]) * scale
            width = max(
                1, int(round(float(np.mean(h.width[starts[c] : starts[c] + lengths[c]])) * scale))
            )
            draw.line(
                list(zip(xs.tolist(), ys.tolist(), strict=True)),
                fill=tuple(colours[c]),
                width=width,
            )
    return _png(img, io)


def _png(img, io) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False)
    return buf.getvalue()
