"""Reports: Markdown with assets beside it, and a self-contained HTML page with embedded images."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import imageio.v3 as iio
import matplotlib
import numpy as np
import pytest

from rac_core.eval import Report
from rac_core.eval.report import image_grid, upscale

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def _image(height: int, width: int, value: int = 0) -> np.ndarray:
    image = np.full((height, width, 3), value, np.uint8)
    image[0, 0] = (255, 0, 0)
    return image


@pytest.fixture()
def written(tmp_path: Path) -> tuple[Path, Path]:
    report = Report("A <b>test</b> report", tmp_path / "report")
    report.paragraph("Before any heading, with **bold** and `code`.")
    report.heading("Numbers")
    report.table(
        ["model", "PSNR"],
        [["ra", 24.1], ["<script>alert(1)</script>", "a|b"]],
        caption="Scores",
    )
    report.heading("Pictures")
    report.image(_image(4, 5), "still image", caption="a still", scale=3)
    # Distinct frames: the GIF encoder merges identical consecutive ones.
    frames = np.stack([_image(4, 5, value) for value in (0, 100, 200)])
    report.gif(frames, "rollout", caption="a rollout", scale=2, fps=5)
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [1, 0])
    report.figure(fig, "curve", caption="a curve")
    assert not plt.fignum_exists(fig.number)
    report.gallery(
        [(_image(4, 5), "first"), (_image(6, 2), "second")], "gallery", scale=2
    )
    md_path, html_path = report.write()
    return md_path, html_path


def test_both_files_written(written: tuple[Path, Path], tmp_path: Path) -> None:
    md_path, html_path = written
    assert md_path == tmp_path / "report" / "report.md" and md_path.is_file()
    assert html_path == tmp_path / "report" / "report.html" and html_path.is_file()
    assert not list(md_path.parent.glob(".*.tmp")) and not list(
        (md_path.parent / "assets").glob(".*.tmp")
    )


def test_html_is_self_contained(written: tuple[Path, Path]) -> None:
    page = written[1].read_text()
    assert not re.search(r"""(src|href)=["'](?!data:)""", page)
    assert "assets/" not in page
    assert page.count("data:image/gif;base64,") == 1
    assert page.count("data:image/png;base64,") == 4
    assert (
        page.count("<section>") == 3
        and "<thead>" in page
        and "<figcaption>a rollout</figcaption>" in page
    )
    assert "<strong>bold</strong>" in page and "<code>code</code>" in page


def test_embedded_gif_decodes_to_upscaled_frames(written: tuple[Path, Path]) -> None:
    page = written[1].read_text()
    data = re.search(r"data:image/gif;base64,([A-Za-z0-9+/=]+)", page).group(1)
    frames = iio.imread(base64.b64decode(data), index=None)
    assert frames.shape == (3, 8, 10, 3)
    assert iio.immeta(base64.b64decode(data))["loop"] == 0


def test_markdown_references_assets_on_disk(written: tuple[Path, Path]) -> None:
    md_path = written[0]
    text = md_path.read_text()
    links = re.findall(r"\]\((assets/[^)]+)\)", text)
    sizes = {
        "assets/still_image.png": (12, 15),
        "assets/rollout.gif": (8, 10),
        "assets/curve.png": (300, 400),
        "assets/gallery_0.png": (8, 10),
        "assets/gallery_1.png": (12, 4),
    }
    assert sorted(links) == sorted(sizes)
    for link, size in sizes.items():
        path = md_path.parent / link
        assert path.is_file(), link
        assert iio.imread(path, index=0).shape[:2] == size, link
    assert text.startswith("# A &lt;b&gt;test&lt;/b&gt; report\n")


def test_table_cells_escaped(written: tuple[Path, Path]) -> None:
    md_path, html_path = written
    page = html_path.read_text()
    assert "<script>" not in page
    assert "<td>&lt;script&gt;alert(1)&lt;/script&gt;</td>" in page
    assert "<caption>Scores</caption>" in page
    text = md_path.read_text()
    assert "<script>" not in text and r"a\|b" in text


def test_duplicate_asset_name(tmp_path: Path) -> None:
    report = Report("r", tmp_path)
    report.image(_image(2, 2), "same name")
    with pytest.raises(
        ValueError, match=r"duplicate asset name 'same_name'.*same_name\.png"
    ):
        report.image(_image(2, 2), "same_name")
    # Case-insensitively: on macOS and Windows these would be one file.
    with pytest.raises(
        ValueError, match="duplicate asset name 'Same Name.png': assets/same_name.png"
    ):
        report.image(_image(2, 2), "Same Name.png")


@pytest.mark.parametrize(
    ("array", "received"),
    [
        (np.zeros((4, 5), np.uint8), r"shape \(4, 5\) dtype uint8"),
        (np.zeros((4, 5, 3), np.float32), r"shape \(4, 5, 3\) dtype float32"),
        (np.zeros((4, 5, 4), np.uint8), r"shape \(4, 5, 4\) dtype uint8"),
    ],
)
def test_bad_image(tmp_path: Path, array: np.ndarray, received: str) -> None:
    with pytest.raises(
        ValueError, match=rf"image must be a uint8 array \[H, W, 3\], got {received}"
    ):
        Report("r", tmp_path).image(array, "bad")


def test_bad_gif_and_gallery(tmp_path: Path) -> None:
    report = Report("r", tmp_path)
    with pytest.raises(
        ValueError,
        match=r"frames must be a uint8 array \[T, H, W, 3\], got shape \(4, 5, 3\)",
    ):
        report.gif(np.zeros((4, 5, 3), np.uint8), "bad")
    with pytest.raises(ValueError, match=r"items\[1\]\[0\] must be .* dtype int64"):
        report.gallery(
            [(_image(2, 2), "ok"), (np.zeros((2, 2, 3), np.int64), "bad")], "g"
        )
    # A failed gallery claims none of its names.
    report.gallery([(_image(2, 2), "ok")], "g")


def test_image_grid_shape() -> None:
    images = [_image(4, 5, value) for value in range(5)]
    grid = image_grid(images, columns=3, pad=2)
    assert grid.shape == (2 * 4 + 2, 3 * 5 + 2 * 2, 3) and grid.dtype == np.uint8
    assert (grid[4:6] == 255).all()
    np.testing.assert_array_equal(grid[6:10, 7:12], images[4])
    assert image_grid(images[:2], columns=4, pad=0).shape == (4, 10, 3)
    with pytest.raises(ValueError, match=r"images\[1\] has shape \(4, 6, 3\)"):
        image_grid([_image(4, 5), _image(4, 6)], columns=2)


def test_upscale_images_and_frames() -> None:
    image = _image(2, 3)
    assert upscale(image, 3).shape == (6, 9, 3)
    assert upscale(np.stack([image] * 4), 2).shape == (4, 4, 6, 3)
    np.testing.assert_array_equal(
        upscale(image, 2)[:2, :2], np.broadcast_to(image[0, 0], (2, 2, 3))
    )
    with pytest.raises(ValueError, match="scale must be a positive integer"):
        upscale(image, 0)
