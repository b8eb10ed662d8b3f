"""The recording as a user opens it: the default blueprint (whole-run time ranges, which
entities each view holds, one colour per series), the star camera's display stretch, the
sigma at one point of the filter's cycle, the tracker's states and change log."""

from __future__ import annotations

import numpy as np
import pytest
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from citlalli import palette as P
from citlalli.scenarios.app.recording import (
    TIMELINE,
    UNREAD,
    Recorder,
    default_blueprint,
    display_to_dn,
    label_subset,
    series_styles,
    stretch_frame,
    stretch_lut,
)
from citlalli.startracker.readout import WindowedImage

N_WHEELS = 4


def views(container):
    for x in container.contents or []:
        if isinstance(x, rrb.View):
            yield x
        else:
            yield from views(x)


@pytest.fixture(scope="module")
def blueprint_views():
    return {v.name: v for v in views(default_blueprint(N_WHEELS).root_container)}


def kinds(ranges, i: int = 0) -> tuple[str, str]:
    """(start kind, end kind) of the ``i``-th of an arrow array of time ranges."""
    out = []
    for side in ("start", "end"):
        u = ranges.field(side)
        code = u.type_codes[i].as_py()
        out.append(u.type.field(u.type.type_codes.index(code)).name)
    return tuple(out)


def time_ranges(view) -> dict[str, tuple[str, str]]:
    """timeline -> (start kind, end kind) of the data a view queries."""
    arr = view.properties["VisibleTimeRanges"].ranges.as_arrow_array()
    return {tl: kinds(arr.field(1), i) for i, tl in enumerate(arr.field(0).to_pylist())}


def axis_range(view) -> tuple[str, str]:
    """(start kind, end kind) of the time axis a view shows."""
    axis = view.properties["TimeAxis"]
    return kinds(axis.view_range.as_arrow_array())


def test_every_plot_shows_the_whole_run(blueprint_views):
    timed = [
        v
        for v in blueprint_views.values()
        if isinstance(v, (rrb.TimeSeriesView, rrb.StateTimelineView))
    ]
    assert len(timed) == 5
    for v in timed:
        assert time_ranges(v) == {TIMELINE: ("Infinite", "Infinite")}, v.name
        assert axis_range(v) == ("Infinite", "Infinite"), v.name


def test_views_hold_their_series(blueprint_views):
    by_origin = {}
    for v in blueprint_views.values():
        by_origin.setdefault(str(v.origin), []).append(v)
    speeds, torques = (
        blueprint_views[n].contents for n in ("wheel speeds (rpm)", "wheel torques (mN m)")
    )
    assert speeds == [f"/wheels/speed_rpm_{k}" for k in range(1, N_WHEELS + 1)]
    assert torques == [f"/wheels/torque_mNm_{k}" for k in range(1, N_WHEELS + 1)]
    assert {str(v.origin) for v in blueprint_views.values()} >= {
        "/world",
        "/camera",
        "/error",
        "/bias",
        "/tracker",
    }
    modes = next(v for v in blueprint_views.values() if isinstance(v, rrb.StateTimelineView))
    assert modes.contents == ["/tracker/mode", "/tracker/reason"]
    # Every styled series lands in exactly one time-series view.
    styles = series_styles(N_WHEELS)
    plots = [v for v in blueprint_views.values() if isinstance(v, rrb.TimeSeriesView)]
    for key in styles:
        holders = [
            v
            for v in plots
            if (
                key in v.contents
                if isinstance(v.contents, list)
                else key.startswith(f"{v.origin}/")
            )
        ]
        assert len(holders) == 1, key


def test_series_colours(blueprint_views):
    styles = series_styles(N_WHEELS)
    groups: dict[str, list[str]] = {}
    for key in styles:
        groups.setdefault(key.rsplit("/", 1)[0] + ("/speed" if "speed" in key else ""), []).append(
            key
        )
    for keys in groups.values():  # within a view, no two series look alike
        looks = {(styles[k][1], styles[k][2]) for k in keys}
        assert len(looks) == len(keys), keys
        assert len({styles[k][0] for k in keys}) == len(keys)
    for ax in "xyz":  # an estimate and its truth: one hue, a shade and a width apart
        est, true = styles[f"/bias/est_{ax}"], styles[f"/bias/true_{ax}"]
        assert est[1][:3] == true[1][:3] and true[1][3] < 255 and true[2] > est[2]
    hues = {styles[f"/bias/est_{ax}"][1][:3] for ax in "xyz"}
    assert len(hues) == 3
    # The error's bounds in its hue; roll's both signs.
    assert styles["/error/roll_3sigma"][1][:3] == styles["/error/roll"][1][:3]
    assert styles["/error/cross_3sigma"][1][:3] == styles["/error/cross"][1][:3]
    assert styles["/error/cross"][1][:3] != styles["/error/roll"][1][:3]
    # Every opaque colour reads on both themes' backgrounds.
    for c in {s[1][:3] for s in styles.values()} | set(P.SERIES) | set(P.REASON_COLOURS.values()):
        assert P.contrast(c, P.DARK_BACKGROUND) >= 3.0, c
        assert P.contrast(c, P.LIGHT_BACKGROUND) >= 3.0, c


# The display stretch ----------------------------------------------------------------------
BG_DN, NOISE_DN, MAX_DN = 26.0, 4.4, 4095.0  # the default camera's frames (measured)


def star_frame(peak_above_bg: float, seed: int = 0, size: int = 256):
    """A frame of gaussian noise on the background with one star (PSF sigma 0.8 px) of the
    given peak at its centre, and the star's pixel."""
    rng = np.random.default_rng(seed)
    img = rng.normal(BG_DN, NOISE_DN, (size, size))
    c = size // 2
    v, u = np.mgrid[0:size, 0:size]
    img += peak_above_bg * np.exp(-((u - c) ** 2 + (v - c) ** 2) / (2 * 0.8**2))
    return np.clip(np.rint(img), 0, MAX_DN).astype(np.uint16), (c, c)


def logged_images(path) -> list[np.ndarray]:
    import cv2

    out = []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != "/camera/image":
            continue
        rb = chunk.to_record_batch()
        if "EncodedImage:blob" in rb.schema.names:
            for b in rb.column("EncodedImage:blob").to_pylist():
                if b:
                    out.append(cv2.imdecode(np.frombuffer(bytes(b[0]), np.uint8), -1))
    return out


def recorder(tmp_path, name="t"):
    c = np.sqrt(0.5)
    axes_b = np.array([[c, 0, c], [0, c, c], [-c, 0, c], [0, -c, c]]).T  # a pyramid, (3, 4)
    return Recorder(tmp_path / f"{name}.rrd", name, [0.1, 0.1, 0.3], axes_b, np.eye(3))


def test_a_star_at_the_detection_limit_stands_clear_in_the_logged_jpeg(tmp_path):
    # The tracker detects at background + 5 sigma (centroid.sigma_k).
    img, (v, u) = star_frame(5 * NOISE_DN)
    rec = recorder(tmp_path)
    rec.frame(0.0, img, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, int), MAX_DN)
    rec.commit()
    (shown,) = logged_images(tmp_path / "t.rrd")
    assert shown.shape == img.shape and shown.dtype == np.uint8
    sky = shown[:96, :96].astype(float)
    star = float(shown[v, u])
    # Well above the sky's median and its grain (a 5 sigma peak is 5 noise sigmas over the sky
    # in DN; the stretch keeps most of that), above the sky's 99th percentile, not saturated,
    # the sky not clipped to black.
    assert star - np.median(sky) >= 40 and star - np.median(sky) >= 3 * sky.std()
    assert star > np.percentile(sky, 99)
    assert np.median(sky) <= 10 and star < 200
    # The old display, sqrt(DN / max), put that star 7 levels over the sky.
    old = np.sqrt(np.array([BG_DN, BG_DN + 5 * NOISE_DN]) / MAX_DN) * 255
    assert old[1] - old[0] < 8


def test_the_stretch_is_monotonic_and_invertible():
    lut = stretch_lut(BG_DN, NOISE_DN, MAX_DN, size=4096)
    assert lut[0] == 0 and lut[-1] == 255 and (np.diff(lut.astype(int)) >= 0).all()
    assert lut[int(BG_DN)] == 0  # the sky itself is black
    dn = np.array([BG_DN + 3 * NOISE_DN, BG_DN + 5 * NOISE_DN, 500.0, 3000.0])
    back = display_to_dn(lut[dn.astype(int)], BG_DN, NOISE_DN, MAX_DN)
    # One display level is a DN range that widens with brightness; the inverse stays in it.
    step = display_to_dn(lut[dn.astype(int)] + 1.0, BG_DN, NOISE_DN, MAX_DN) - back
    assert (np.abs(back - dn) <= step + 1).all()


def test_a_windowed_frame_shows_its_windows_apart():
    img, (v, u) = star_frame(1000.0, size=128)  # a typical star's peak
    boxes = np.array([[v - 11, v + 12, u - 11, u + 12]], np.int64)
    win = WindowedImage.cut(img, boxes)
    shown, (bg, sigma, white) = stretch_frame(win, MAX_DN)
    assert white == pytest.approx(bg + 250 * sigma)
    assert abs(bg - BG_DN) < 2 and abs(sigma - NOISE_DN) < 1.5
    # The unread pixels dark grey, the window's sky darker (black), its star bright.
    assert shown[0, 0] == UNREAD and shown[v, u] > 150
    assert np.median(shown[v - 11 : v + 12, u - 11 : u + 12]) < UNREAD / 2


def test_labels_only_where_they_do_not_collide():
    uv = np.array([[100.0, 100.0], [120.0, 110.0], [600.0, 100.0], [100.0, 400.0]])
    keep = label_subset(uv)
    assert list(keep) == [1, 2, 3]  # 0's label would cover star 1 (just below it)
    # A label never covers another star's ring (an unmatched one included).
    assert list(label_subset(uv[2:], others=[[600.0, 160.0]])) == [1]


# The recording's own content ---------------------------------------------------------------
def read(path):
    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def column(batches, name):
    vals = []
    for rb in batches:
        if name in rb.schema.names:
            vals += rb.column(name).to_pylist()
    return vals


def seconds(ts):
    return [x.total_seconds() for x in ts]


def test_sigma_at_frame_times_states_on_change_and_one_timeline(tmp_path):
    rec = recorder(tmp_path)
    # Logs at 2 Hz, frames at 5 Hz: the logs at 0, 1, 2, ... s fall on frames.
    for k in range(12):
        t = 0.5 * k
        sig = 12.0 if k % 2 else 18.0  # what the filter shows 0.1 / 0.2 s after an update
        rec.state(
            t, np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]), [1.0, 0, 0], [0, 0, -1.0],
            2.0, -3.0, sig, sig, [0.1, 0.2, 0.3], [0.1, 0.2, 0.3], [1.0] * 4, [0.01] * 4,
        )  # fmt: skip
    t = np.arange(0.0, 6.0, 0.2)
    modes = ["LIS"] + ["TRACKING"] * (len(t) - 1)
    reasons = ["OK"] * len(t)
    reasons[10] = "NO_MATCH"
    rec.tracker_rows(t[:15], modes[:15], reasons[:15])
    rec.tracker_rows(t[15:], modes[15:], reasons[15:])
    rec.commit()
    data = read(tmp_path / "t.rrd")
    sig_t = seconds(column(data["/error/cross_3sigma"], TIMELINE))
    assert sig_t == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    sig = [x[0] for x in column(data["/error/roll_minus_3sigma"], "Scalars:scalars") if x]
    assert sig == [-18.0] * 6
    assert len(column(data["/error/roll"], TIMELINE)) == 12
    # A text line per change (first state, to TRACKING, NO_MATCH, back to OK), no more.
    text = [x[0] for x in column(data["/tracker"], "TextLog:text") if x]
    assert len(text) == 4 and "NO_MATCH" in text[2]
    mode = [x for x in column(data["/tracker/mode"], "StateChange:state") if x]
    reason = [x for x in column(data["/tracker/reason"], "StateChange:state") if x]
    assert [m[0] for m in mode] == ["LIS", "TRACKING"]
    assert [r[0] for r in reason] == ["OK", "NO_MATCH", "OK"]
    # sim_time is the only timeline: no log_time / log_tick on anything.
    names = {n for batches in data.values() for rb in batches for n in rb.schema.names}
    assert TIMELINE in names and "log_time" not in names and "log_tick" not in names
    # The blueprint travels in the file.
    assert len(RrdReader(str(tmp_path / "t.rrd")).blueprints()) == 1
    # The series carry their styles.
    styles = series_styles(N_WHEELS)
    colour = column(data["/bias/true_x"], "SeriesLines:colors")
    assert colour and colour[0][0] == int.from_bytes(bytes(styles["/bias/true_x"][1]), "big")


def test_centroids_identified_and_unmatched_apart(tmp_path):
    img, _ = star_frame(100.0)
    rec = recorder(tmp_path)
    cents = np.array([[50.0, 50.0], [150.0, 60.0], [200.0, 200.0]])
    matched = cents[:2] + 0.01  # the third centroid is not identified
    rec.frame(1.0, img, cents, matched, np.array([11, 22]), MAX_DN)
    rec.commit()
    data = read(tmp_path / "t.rrd")
    for key in ("/camera/centroids", "/camera/unmatched", "/camera/identified", "/camera/labels"):
        assert key in data, key
    strips = [s for s in column(data["/camera/unmatched"], "LineStrips2D:strips") if s]
    assert len(strips[0]) == 4  # one "x" (four arms) for the one unmatched centroid
    arms = np.array(strips[0])
    assert np.allclose(arms.reshape(-1, 2).mean(axis=0), [200.0, 200.0])
    rings = [c for c in column(data["/camera/identified"], "Ellipses2D:centers") if c]
    assert len(rings[0]) == 2
    colours = {
        k: column(data[k], colour_column(data[k]))
        for k in ("/camera/centroids", "/camera/unmatched", "/camera/identified")
    }
    assert len({str(v) for v in colours.values()}) == 3


def colour_column(batches):
    for rb in batches:
        for n in rb.schema.names:
            if n.endswith(":colors"):
                return n
    return ""


def test_the_palette_in_matplotlib():
    # The Monte Carlo report (and the characterization plots) take the same hues.
    from matplotlib.colors import to_rgba

    for c in P.SERIES:
        assert np.allclose(to_rgba(P.hex_(c)), [*(np.array(c) / 255), 1.0])
    assert np.allclose(to_rgba(P.hex_(P.shade(P.BLUE, 51)))[3], 0.2)


def test_the_halo_widens_stars_not_the_sky():
    from citlalli.scenarios.app.recording import HALO_PX, HALO_SHARE, halo

    img = np.zeros((32, 32), np.uint8)
    img[10, 10] = 200  # a star's peak
    img[10, 11] = 120  # its neighbour
    img[25, 25] = 30  # a sky speckle under the level
    out = halo(img.copy(), level=50)
    assert out[10, 10] == 200 and out[10, 11] == 120  # the star's own pixels kept
    assert out[10 + HALO_PX, 10] >= int(200 * HALO_SHARE) - 1
    assert out[10 + HALO_PX + 2, 10] == 0  # no farther
    assert out[25, 26] == 0 and out[25, 25] == 30  # the speckle alone
    # A lone pixel over the level (a hot pixel) gets no halo where a star's neighbours count.
    img[10, 9] = img[9, 10] = 60
    img[20, 5] = 220
    out = halo(img.copy(), level=50, lit=40)
    assert out[10 + HALO_PX, 10] >= int(200 * HALO_SHARE) - 1 and out[20, 7] == 0
