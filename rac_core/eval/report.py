"""Experiment reports: a Markdown file with its images beside it, and one self-contained HTML page.

Build a :class:`Report` element by element, then write it::

    report = Report("Push, Franka", Path("runs/push/report"))
    report.heading("Prediction")
    report.table(["model", "world PSNR"], [["ra", "24.1"], ["vf", "22.3"]])
    report.gif(frames, "rollout", caption="ra, sequence 0", scale=4)
    md_path, html_path = report.write()

``report.md`` links ``assets/<name>.png|gif`` (so it renders on GitHub); ``report.html``
embeds every image as a base64 data URI and opens from anywhere. Images are numpy
uint8 RGB arrays [H, W, 3], GIF frames [T, H, W, 3].
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rac_core.io import atomic_write_bytes, atomic_write_text, encode_gif, encode_png, figure_png

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Report", "image_grid", "upscale"]

_MIME = {".png": "image/png", ".gif": "image/gif"}
_CSS = """
body { font-family: system-ui, sans-serif; max-width: 72rem; margin: 2rem auto;
       padding: 0 1rem; color: #222; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: 0.3rem 0.7rem; text-align: left; }
thead { background: #f3f3f3; }
caption, figcaption { color: #555; font-size: 0.9rem; padding: 0.3rem 0; }
figure { display: inline-block; margin: 0.5rem 1rem 0.5rem 0; vertical-align: top; }
img { image-rendering: pixelated; max-width: 100%; }
code { background: #f3f3f3; padding: 0 0.2rem; }
.gallery figure { margin-right: 0.4rem; }
.gallery figcaption { font-size: 0.8rem; }
"""


def _check_image(array: object, argument: str, ndim: int = 3) -> np.ndarray:
    """``array`` as a non-empty uint8 array [H, W, 3] (``ndim`` 3) or [T, H, W, 3] (4), else ValueError."""
    array = np.asarray(array)
    if (
        array.ndim != ndim
        or array.dtype != np.uint8
        or array.shape[-1] != 3
        or not array.size
    ):
        layout = "[H, W, 3]" if ndim == 3 else "[T, H, W, 3]"
        raise ValueError(
            f"{argument} must be a uint8 array {layout}, got shape {array.shape} dtype {array.dtype}"
        )
    return array


def upscale(image_or_frames: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour upscaling: [H, W, C] or [T, H, W, C] -> [..., H * scale, W * scale, C]."""
    if not isinstance(scale, (int, np.integer)) or scale < 1:
        raise ValueError(f"scale must be a positive integer, got {scale!r}")
    if image_or_frames.ndim not in (3, 4):
        raise ValueError(
            f"image_or_frames must be [H, W, C] or [T, H, W, C], got shape {image_or_frames.shape}"
        )
    return image_or_frames.repeat(scale, axis=-3).repeat(scale, axis=-2)


def image_grid(
    images: Sequence[np.ndarray], columns: int, pad: int = 2, pad_value: int = 255
) -> np.ndarray:
    """Tile equally sized uint8 images [H, W, 3] row by row, ``pad`` pixels of ``pad_value`` between them.

    Returns:
        [R * (H + pad) - pad, C * (W + pad) - pad, 3] uint8 with C = min(columns, len(images)) and
        R = ceil(len(images) / C); cells after the last image stay ``pad_value``.
    """
    if not images or columns < 1:
        raise ValueError(
            f"image_grid needs images and columns >= 1, got {len(images)} images, {columns} columns"
        )
    height, width, _ = _check_image(images[0], "images[0]").shape
    for i, image in enumerate(images):
        if _check_image(image, f"images[{i}]").shape != images[0].shape:
            raise ValueError(
                f"images[{i}] has shape {image.shape}, images[0] {images[0].shape}"
            )
    columns = min(columns, len(images))
    rows = -(-len(images) // columns)
    grid = np.full(
        (rows * (height + pad) - pad, columns * (width + pad) - pad, 3),
        pad_value,
        np.uint8,
    )
    for i, image in enumerate(images):
        y, x = (height + pad) * (i // columns), (width + pad) * (i % columns)
        grid[y : y + height, x : x + width] = image
    return grid


def _md_text(text: object) -> str:
    """Plain text for a Markdown caption or table cell: no markup, no raw HTML, one line."""
    text = re.sub(r"([\\`*_\[\]|])", r"\\\1", " ".join(str(text).split()))
    return html.escape(text, quote=False)


def _md_table(header: Sequence[object], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table; cells are already Markdown."""
    lines = [header, *rows]
    table = ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return "\n".join([table[0], "|---" * len(header) + "|", *table[1:]])


def _html_row(cells: Sequence[object], tag: str) -> str:
    return (
        "<tr>"
        + "".join(f"<{tag}>{html.escape(str(c))}</{tag}>" for c in cells)
        + "</tr>"
    )


def _inline_html(text: str) -> str:
    """Escaped text, keeping the two bits of Markdown paragraphs may use: **bold** and `code`."""
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(text))
    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)


class Report:
    """A report in ``folder``: ``report.md`` + ``assets/`` and a self-contained ``report.html``.

    Elements are kept in memory (images already encoded) until :meth:`write`.
    """

    def __init__(self, title: str, folder: Path) -> None:
        self.title = title
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._assets: dict[str, bytes] = {}
        self._md: list[str] = [f"# {_md_text(title)}"]
        # One list of HTML parts per <section>; the first holds what comes before any heading.
        self._sections: list[list[str]] = [[]]

    def heading(self, text: str, level: int = 2) -> None:
        """Start a new section titled ``text`` (level 1-6; the report title is level 1)."""
        if level not in range(1, 7):
            raise ValueError(f"level must be 1-6, got {level!r}")
        self._md.append(f"{'#' * level} {_md_text(text)}")
        self._sections.append([f"<h{level}>{html.escape(text)}</h{level}>"])

    def paragraph(self, text: str) -> None:
        """A paragraph; Markdown gets ``text`` as is, HTML escaped, with **bold** and `code` kept."""
        self._md.append(text)
        self._sections[-1].append(f"<p>{_inline_html(text)}</p>")

    def table(
        self,
        header: Sequence[str],
        rows: Sequence[Sequence[object]],
        caption: str | None = None,
    ) -> None:
        """A table; every row has ``len(header)`` cells, each shown as ``str(cell)``."""
        if not header:
            raise ValueError("table needs a header")
        for i, row in enumerate(rows):
            if len(row) != len(header):
                raise ValueError(
                    f"rows[{i}] has {len(row)} cells, the header {len(header)}"
                )
        md = _md_table(
            [_md_text(h) for h in header], [[_md_text(c) for c in r] for r in rows]
        )
        self._md.append(f"*{_md_text(caption)}*\n\n{md}" if caption else md)
        head = f"<caption>{html.escape(caption)}</caption>" if caption else ""
        head += f"<thead>{_html_row(header, 'th')}</thead>"
        body = "".join(_html_row(row, "td") for row in rows)
        self._sections[-1].append(f"<table>{head}<tbody>{body}</tbody></table>")

    def image(
        self, image: np.ndarray, name: str, caption: str | None = None, scale: int = 1
    ) -> None:
        """A PNG of ``image`` [H, W, 3] uint8, upscaled by ``scale`` (nearest neighbour)."""
        data = encode_png(upscale(_check_image(image, "image"), scale))
        self._add_figure(self._filename(name, ".png"), data, caption)

    def gif(
        self,
        frames: np.ndarray,
        name: str,
        caption: str | None = None,
        scale: int = 1,
        fps: float = 4.0,
    ) -> None:
        """A looping GIF of ``frames`` [T, H, W, 3] uint8 at ``fps``, upscaled by ``scale``
        (see :func:`rac_core.io.encode_gif`)."""
        data = encode_gif(upscale(_check_image(frames, "frames", ndim=4), scale), fps)
        self._add_figure(self._filename(name, ".gif"), data, caption)

    def figure(self, fig: Figure, name: str, caption: str | None = None) -> None:
        """A matplotlib figure as a PNG at dpi 100; the figure is closed afterwards."""
        import matplotlib.pyplot as plt

        data = figure_png(fig)
        plt.close(fig)
        self._add_figure(self._filename(name, ".png"), data, caption)

    def gallery(
        self, items: Sequence[tuple[np.ndarray, str]], name: str, scale: int = 1
    ) -> None:
        """Images side by side, each with a small caption; saved as ``<name>_<i>.png``.

        Args:
            items: (image [H, W, 3] uint8, caption) pairs; sizes may differ.
        """
        if not items:
            raise ValueError("gallery needs at least one item")
        images = [
            upscale(_check_image(image, f"items[{i}][0]"), scale)
            for i, (image, _) in enumerate(items)
        ]
        filenames = [self._filename(f"{name}_{i}", ".png") for i in range(len(items))]
        captions = [caption for _, caption in items]
        pairs = list(zip(filenames, captions, strict=True))
        for filename, image in zip(filenames, images, strict=True):
            self._assets[filename] = encode_png(image)
        links = [f"![{_md_text(c)}](assets/{f})" for f, c in pairs]
        self._md.append(_md_table([_md_text(c) for c in captions], [links]))
        figures = "".join(self._figure_html(f, c) for f, c in pairs)
        self._sections[-1].append(f'<div class="gallery">{figures}</div>')

    def write(self) -> tuple[Path, Path]:
        """Write ``assets/*``, then ``report.md`` and ``report.html`` (each atomically); return (md, html)."""
        # Assets first, so a report.md on disk never links an image that is not there yet.
        for filename, data in self._assets.items():
            atomic_write_bytes(self.folder / "assets" / filename, data)
        md_path, html_path = self.folder / "report.md", self.folder / "report.html"
        atomic_write_text(md_path, "\n\n".join(self._md) + "\n")
        atomic_write_text(html_path, self._html())
        return md_path, html_path

    def _filename(self, name: str, suffix: str) -> str:
        """The sanitised file name for asset ``name``; raises ValueError if the report has it already."""
        filename = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".")
        if not filename:
            raise ValueError(f"asset name {name!r} has no usable characters")
        if not filename.endswith(suffix):
            filename += suffix
        # Compared case-insensitively: on macOS and Windows a.png and A.png are one file.
        taken = [f for f in self._assets if f.lower() == filename.lower()]
        if taken:
            raise ValueError(
                f"duplicate asset name {name!r}: assets/{taken[0]} is already in this report"
            )
        return filename

    def _add_figure(self, filename: str, data: bytes, caption: str | None) -> None:
        self._assets[filename] = data
        alt = _md_text(caption or Path(filename).stem)
        self._md.append(
            f"![{alt}](assets/{filename})"
            + (f"\n\n*{_md_text(caption)}*" if caption else "")
        )
        self._sections[-1].append(self._figure_html(filename, caption))

    def _figure_html(self, filename: str, caption: str | None) -> str:
        uri = (
            f"data:{_MIME[Path(filename).suffix]};base64,"
            + base64.b64encode(self._assets[filename]).decode()
        )
        alt = html.escape(caption or Path(filename).stem)
        figcaption = (
            f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
        )
        return f'<figure><img src="{uri}" alt="{alt}">{figcaption}</figure>'

    def _html(self) -> str:
        sections = "\n".join(
            "<section>\n" + "\n".join(parts) + "\n</section>"
            for parts in self._sections
            if parts
        )
        return (
            '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{html.escape(self.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            f"<h1>{html.escape(self.title)}</h1>\n{sections}\n</body>\n</html>\n"
        )
