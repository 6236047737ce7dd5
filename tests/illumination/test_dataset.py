import cv2
import numpy as np
import pytest

from pixelpilot.worlds.illumination.dataset import load_vehicles, read_manifest, split_captures
from pixelpilot.core.errors import PixelpilotError


def _write(tmp_path, rows, make_images=True, header="vehicle,lamp1,lamp2,capture,path"):
    (tmp_path / "img").mkdir(exist_ok=True)
    lines = [header]
    for v, a, b, k in rows:
        rel = f"img/{v}_{a}_{b}_{k}.png"
        if make_images:
            cv2.imwrite(str(tmp_path / rel), np.full((6, 8, 3), (a + b) // 2, np.uint8))
        lines.append(f"{v},{a},{b},{k},{rel}")
    (tmp_path / "manifest.csv").write_text("\n".join(lines) + "\n")
    return tmp_path / "manifest.csv"


GRID = [("car", a, b, k) for a in (0, 254) for b in (0, 100, 254) for k in (0, 1, 2)]


def test_valid_manifest_loads_sorted_by_combined_level(tmp_path):
    m = _write(tmp_path, GRID)
    (v,) = load_vehicles([m])
    assert v.images.shape == (6, 3, 3, 6, 8)
    assert list(v.level) == sorted(v.level)
    assert v.level[0] == 0 and v.level[-1] == 254
    # pixel value was written as the mean level
    assert v.images[3, 0, 0, 0, 0] == (int(v.lamps[3].sum()) // 2)


def test_resize_on_load(tmp_path):
    (v,) = load_vehicles([_write(tmp_path, GRID)], size=(4, 4))
    assert v.images.shape[-2:] == (4, 4)


def test_missing_file_names_the_row(tmp_path):
    m = _write(tmp_path, GRID)
    (tmp_path / "img" / "car_254_100_1.png").unlink()
    with pytest.raises(PixelpilotError, match=r"row \d+: image file .*car_254_100_1.png not found"):
        read_manifest(m)


def test_level_out_of_range_names_the_row(tmp_path):
    m = _write(tmp_path, GRID[:3] + [("car", 300, 0, 0)])
    with pytest.raises(PixelpilotError, match=r"row 5: lamp1=300 is outside 0-254"):
        read_manifest(m)


def test_non_integer_level(tmp_path):
    m = _write(tmp_path, GRID, make_images=True)
    text = m.read_text().replace("car,0,0,0,", "car,zero,0,0,", 1)
    m.write_text(text)
    with pytest.raises(PixelpilotError, match=r"row 2: lamp1='zero' is not an integer"):
        read_manifest(m)


def test_incomplete_grid(tmp_path):
    rows = [r for r in GRID if not (r[1] == 254 and r[2] == 100)]
    with pytest.raises(PixelpilotError, match=r"incomplete grid for vehicle 'car': no image for lamp1=254, lamp2=100"):
        read_manifest(_write(tmp_path, rows))


def test_uneven_captures(tmp_path):
    rows = [r for r in GRID if not (r[1] == 0 and r[2] == 0 and r[3] == 2)]
    with pytest.raises(PixelpilotError, match=r"lamp1=0, lamp2=0 has 2 captures, other settings have 3"):
        read_manifest(_write(tmp_path, rows))


def test_bad_header(tmp_path):
    with pytest.raises(PixelpilotError, match="header must be vehicle,lamp1,lamp2,capture,path"):
        read_manifest(_write(tmp_path, GRID, header="car,l1,l2,k,file"))


def test_unreadable_image_names_the_row(tmp_path):
    m = _write(tmp_path, GRID)
    (tmp_path / "img" / "car_0_100_0.png").write_bytes(b"not a png")
    with pytest.raises(PixelpilotError, match=r"row \d+: cannot read image .*car_0_100_0.png"):
        load_vehicles([m])


def test_missing_manifest(tmp_path):
    with pytest.raises(PixelpilotError, match="manifest .* not found"):
        read_manifest(tmp_path / "nope.csv")


def test_split_is_two_to_one_per_setting_and_disjoint(tmp_path):
    (v,) = load_vehicles([_write(tmp_path, GRID)])
    rng = np.random.default_rng(0)
    v.images = rng.integers(0, 255, v.images.shape, dtype=np.uint8)  # distinct captures
    train, test = split_captures(v, seed=3)
    assert train.images.shape[1] == 2 and test.images.shape[1] == 1
    for s in range(v.n_settings):
        got = {train.images[s, 0].tobytes(), train.images[s, 1].tobytes(), test.images[s, 0].tobytes()}
        assert got == {v.images[s, k].tobytes() for k in range(3)}
