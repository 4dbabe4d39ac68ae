"""Real AFM files in: the three instrument files of shared/fixtures/afm, our writers read back, the faults.

The fixtures (Asylum .ibw, JPK .jpk, WSxM .top, written by real instruments) are read where they
lie, ``shared/fixtures/afm`` beside the repository (or beside its parent: a git worktree), never
copied in; the facts checked are those of their README (shape, channel, pixel size, height range,
the .top header's Z amplitude to its full precision). The orientation convention (row 0 = the top
row of the image as Gwyddion displays it) is checked against each format's raw storage order, read
independently of our readers (igor2's wave, tifffile's page, the raw int16 after the WSxM header),
and through a marker that every writer/reader pair must keep at the top-left.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from msg_tools.afm import AfmFileError, read_scan, write_scan  # noqa: E402
from msg_tools.cli import main as cli_main  # noqa: E402


def _fixtures() -> Path | None:
    """``shared/fixtures/afm`` beside the clone (CI) or beside the worktrees' folder; env override."""
    if os.environ.get("SILC_AFM_FIXTURES"):
        return Path(os.environ["SILC_AFM_FIXTURES"])
    for base in (REPO.parent, REPO.parent.parent):
        candidate = base / "shared" / "fixtures" / "afm"
        if (candidate / "sample_0.ibw").is_file():
            return candidate
    return None


FIXTURES = _fixtures()
needs_fixtures = pytest.mark.skipif(FIXTURES is None, reason="shared/fixtures/afm (the real instrument files) is "
                                    "not beside the repository (nor SILC_AFM_FIXTURES set)")


def _fixture(name: str) -> Path:
    return FIXTURES / name


def _cli(*args: str) -> subprocess.CompletedProcess:
    """``msg-tools afm-info ARGS`` in this process (its exit status, stdout, stderr); one test runs the real
    console process (the missing-library case)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli_main(["afm-info", *args])
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


# --- the real instrument files -----------------------------------------------------------------------------

@needs_fixtures
def test_asylum_ibw_reads_as_its_readme_says():
    scan = read_scan(_fixture("sample_0.ibw"))
    assert scan.format == "ibw" and scan.channel == "HeightTracee"
    assert scan.shape == (512, 512) and scan.height_nm.dtype == np.float64
    assert "ZSensorTrace" in scan.channels and "HeightRetrace" in scan.channels
    # Igor's own wave scaling (m between points): 800 nm over 511 intervals; the README's 1.5625 nm is
    # ScanSize / ScanPoints of the note (AFMReader's choice), 0.2 % smaller
    assert scan.pixel_nm == pytest.approx((800.0 / 511, 800.0 / 511), rel=1e-6)
    assert float(scan.metadata["ScanSize"]) * 1e9 / int(scan.metadata["ScanPoints"]) == pytest.approx(1.5625)
    assert round(float(scan.height_nm.min()), 1) == -845.1 and round(float(scan.height_nm.max()), 1) == -821.9


@needs_fixtures
def test_jpk_reads_as_its_readme_says():
    scan = read_scan(_fixture("sample_0.jpk"))
    assert scan.format == "jpk" and scan.channel == "height_trace"
    assert scan.shape == (256, 256)
    assert scan.pixel_nm == pytest.approx((1.2770, 1.2770), abs=5e-5)
    assert round(float(scan.height_nm.min())) == 3303 and round(float(scan.height_nm.max())) == 3361
    retrace = read_scan(_fixture("sample_0.jpk"), "height_retrace")
    assert retrace.channel == "height_retrace" and not np.array_equal(retrace.height_nm, scan.height_nm)


@needs_fixtures
def test_wsxm_top_keeps_the_z_amplitude_to_its_full_precision():
    scan = read_scan(_fixture("sample_0.top"))
    assert scan.format == "wsxm" and scan.channel == "Topography"
    assert scan.shape == (512, 512)
    assert scan.pixel_nm == pytest.approx((500 / 512, 500 / 512), rel=1e-12)      # 0.9766 nm
    assert scan.metadata["General Info::Z Amplitude"] == "59.7449 nm"
    assert float(scan.height_nm.min()) == 0.0
    assert float(scan.height_nm.max()) == pytest.approx(59.7449, rel=1e-12)     # not 59 (AFMReader: -1.25 %)


@needs_fixtures
def test_orientation_follows_gwyddion_for_every_instrument_format():
    """Row 0 = top as Gwyddion displays it: each importer's flips, checked on the raw storage order."""
    from igor2 import binarywave
    wave = binarywave.load(str(_fixture("sample_0.ibw")))["wave"]["wData"][:, :, 0]   # (x, y), y up in Igor
    ibw = read_scan(_fixture("sample_0.ibw"))
    np.testing.assert_allclose(ibw.height_nm[-1, :], wave[:, 0] * 1e9)     # Igor's first line y=0 at the bottom
    np.testing.assert_allclose(ibw.height_nm[0, :], wave[:, -1] * 1e9)

    import tifffile
    with tifffile.TiffFile(str(_fixture("sample_0.jpk"))) as tif:
        page = next(p for p in tif.pages[1:] if p.tags.get(0x8050) and p.tags[0x8050].value == "height"
                    and not p.tags[0x8051].value)
        stored = page.asarray().astype(np.float64)
    jpk = read_scan(_fixture("sample_0.jpk"))
    # heights are a linear map of the stored integers (negative multiplier): |r| = 1 on the same row only
    assert abs(np.corrcoef(jpk.height_nm[-1], stored[0])[0, 1]) > 0.999999     # JPK's first row at the bottom
    assert abs(np.corrcoef(jpk.height_nm[0], stored[-1])[0, 1]) > 0.999999
    assert abs(np.corrcoef(jpk.height_nm[0], stored[0])[0, 1]) < 0.99

    blob = _fixture("sample_0.top").read_bytes()
    raw = np.frombuffer(blob, "<i2", offset=2996).reshape(512, 512).astype(np.float64)
    top = read_scan(_fixture("sample_0.top"))
    np.testing.assert_allclose(top.height_nm, (raw[::-1, ::-1] - raw.min()) * 59.7449 / (raw.max() - raw.min()))


@needs_fixtures
@pytest.mark.parametrize("name", ["sample_0.ibw", "sample_0.jpk", "sample_0.top"])
def test_afm_info_prints_the_facts(name):
    out = _cli(str(_fixture(name)), "--json")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    scan = read_scan(_fixture(name))
    assert info["shape"] == list(scan.shape) and info["channel"] == scan.channel
    assert info["height_max_nm"] == pytest.approx(float(scan.height_nm.max()))
    table = _cli(str(_fixture(name)))
    assert table.returncode == 0 and f"channel:    {scan.channel}" in table.stdout


# --- our writers, read back -------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".gwy", ".top", ".stp", ".spm", ".npy", ".csv", ".txt"])
def test_writers_round_trip_with_the_marker_at_the_top_left(tmp_path, suffix):
    rng = np.random.default_rng(4)
    height = rng.normal(0.0, 20.0, size=(48, 64)) + np.linspace(0.0, 300.0, 64)[None, :]
    height[:3, :5] = 900.0                                               # the marker: top-left as displayed
    path = write_scan(tmp_path / f"scan{suffix}", height, (250.0, 125.0))
    scan = read_scan(path)
    assert scan.shape == (48, 64) and scan.pixel_nm == pytest.approx((250.0, 125.0), rel=1e-9)
    assert np.unravel_index(np.argmax(scan.height_nm), scan.shape)[0] < 3
    offset = float(scan.height_nm.mean() - height.mean())                # WSxM keeps only the range
    quantum = (height.max() - height.min()) / 65535 if suffix in (".top", ".stp") else 1e-6
    np.testing.assert_allclose(scan.height_nm - offset, height, atol=quantum)
    assert not list(tmp_path.glob(".*partial*")), "the atomic write left its temporary file"


def test_nanoscope_header_scaling_is_hard_value_times_sensitivity(tmp_path):
    """The Z scale of a Nanoscope file (V per 2^32 LSB x nm/V of the soft scale), from the header text."""
    height = np.outer(np.linspace(-100, 100, 32), np.ones(40))
    path = write_scan(tmp_path / "s.spm", height, 100.0)
    header = path.read_bytes()[:4000].decode("latin-1")
    volts = float(header.split("\\@2:Z scale: V [Sens. ZsensSens] (")[1].split(") ")[1].split()[0])
    sens = float(header.split("\\@Sens. ZsensSens: V ")[1].split()[0])
    raw = np.frombuffer(path.read_bytes(), "<i4", offset=40960).reshape(32, 40)
    scan = read_scan(path)
    np.testing.assert_allclose(scan.height_nm, raw[::-1].astype(float) * volts / 2 ** 32 * sens)
    np.testing.assert_allclose(scan.height_nm, height, atol=1e-6)


def test_plain_grid_needs_a_stated_pixel_size(tmp_path):
    np.save(tmp_path / "g.npy", np.ones((4, 5)))
    with pytest.raises(AfmFileError, match="pixel size"):
        read_scan(tmp_path / "g.npy")
    assert read_scan(tmp_path / "g.npy", pixel_nm=(2.0, 3.0)).pixel_nm == (2.0, 3.0)
    (tmp_path / "g.json").write_text(json.dumps({"pixel_nm": 7.5}))
    assert read_scan(tmp_path / "g.npy").pixel_nm == (7.5, 7.5)
    out = _cli(str(tmp_path / "g.npy"), "--pixel-nm", "1", "2")
    assert out.returncode == 0 and "1 x 2 nm (dy x dx)" in out.stdout


# --- faults: one line, status 2, never a traceback -----------------------------------------------------------

def _assert_one_line_error(path: Path, match: str, channel: str | None = None) -> None:
    with pytest.raises(AfmFileError, match=match):
        read_scan(path, channel)
    out = _cli(str(path), *(["--channel", channel] if channel else []))
    assert out.returncode == 2, out
    assert "Traceback" not in out.stderr and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and str(path) in out.stderr


@needs_fixtures
@pytest.mark.parametrize("name", ["sample_0.ibw", "sample_0.jpk", "sample_0.top"])
def test_truncated_instrument_file(tmp_path, name):
    blob = _fixture(name).read_bytes()
    cut = tmp_path / name
    cut.write_bytes(blob[: len(blob) // 2])
    _assert_one_line_error(cut, "truncated")


def test_truncated_written_files(tmp_path):
    for suffix in (".gwy", ".spm"):
        path = write_scan(tmp_path / f"w{suffix}", np.ones((30, 30)), 10.0)
        path.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
        _assert_one_line_error(path, "truncated")


@needs_fixtures
@pytest.mark.parametrize("source,target,reason", [
    ("sample_0.jpk", "x.ibw", "not an Igor binary wave"), ("sample_0.ibw", "x.jpk", "not a JPK image"),
    ("sample_0.ibw", "x.gwy", "not a Gwyddion file"), ("sample_0.jpk", "x.top", "not a WSxM file"),
    ("sample_0.top", "x.spm", "not a Nanoscope file"), ("sample_0.top", "x.npy", "not a readable .npy"),
])
def test_file_that_is_not_what_its_name_says(tmp_path, source, target, reason):
    shutil.copy(_fixture(source), tmp_path / target)
    (tmp_path / "x.json").write_text('{"pixel_nm": 1.0}')
    _assert_one_line_error(tmp_path / target, reason)


def test_unknown_suffix_and_missing_file(tmp_path):
    (tmp_path / "scan.png").write_bytes(b"\x89PNG\r\n")
    _assert_one_line_error(tmp_path / "scan.png", "unknown AFM file suffix")
    _assert_one_line_error(tmp_path / "absent.gwy", "no such file")


@needs_fixtures
def test_missing_height_channel_in_real_files(tmp_path):
    ibw = tmp_path / "phase.ibw"     # the same wave with its channels renamed to non-heights (same length)
    ibw.write_bytes(_fixture("sample_0.ibw").read_bytes().replace(b"HeightTrac", b"PhaseTrace")
                    .replace(b"HeightRetr", b"PhaseRetra").replace(b"ZSensor", b"Ampltde"))
    _assert_one_line_error(ibw, "no height channel")
    top = tmp_path / "bias.top"      # a WSxM image whose Z amplitude is in volts
    volts = _fixture("sample_0.top").read_bytes().replace(b"Z Amplitude: 59.7449 nm", b"Z Amplitude: 59.7449 V ")
    top.write_bytes(volts)
    _assert_one_line_error(top, "no height channel")
    jpk = tmp_path / "nohgt.jpk"     # a JPK file with no channel named *height*
    jpk.write_bytes(_fixture("sample_0.jpk").read_bytes().replace(b"height", b"hXight").replace(b"Height", b"HXight"))
    _assert_one_line_error(jpk, "no height channel")
    _assert_one_line_error(_fixture("sample_0.ibw"), "no channel 'Phase'", channel="Phase")


def test_missing_height_channel_in_gwyddion_file(tmp_path):
    from gwyfile.objects import GwyContainer, GwyDataField, GwySIUnit
    container = GwyContainer()
    container["/0/data"] = GwyDataField(np.zeros((8, 8)), xreal=1e-6, yreal=1e-6, si_unit_xy=GwySIUnit(unitstr="m"),
                                        si_unit_z=GwySIUnit(unitstr="deg"))
    container["/0/data/title"] = "Phase"
    container.tofile(str(tmp_path / "phase.gwy"))
    _assert_one_line_error(tmp_path / "phase.gwy", "no height channel")


def test_missing_reader_library_gives_one_line_and_status_3(tmp_path):
    """Without the optional extra the verb says what to install (a site dir that hides gwyfile)."""
    path = write_scan(tmp_path / "s.gwy", np.ones((8, 8)), 1.0)
    hide = tmp_path / "hide"
    (hide / "gwyfile").mkdir(parents=True)
    (hide / "gwyfile" / "__init__.py").write_text("raise ImportError('hidden by the test')\n")
    env = dict(os.environ, PYTHONPATH=f"{hide}{os.pathsep}{REPO}")
    out = subprocess.run([sys.executable, "-m", "msg_tools.cli", "afm-info", str(path)], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 3 and "pip install '.[afm]'" in out.stderr and "Traceback" not in out.stderr
