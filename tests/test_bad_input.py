"""Every bad input gets a one-line message naming the file and the problem, a distinct exit
code, no traceback, and nothing in the output folder except the errors record (issue 5)."""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from finger3d import errors
from finger3d.cli import main
from pipeline_helpers import (ROOT, contactless_sample, needs_stages, noise_image, ramp_image)

FINGER = contactless_sample()


def _png(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def _jpeg(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG")
    return buf.getvalue()


def _make(tmp: Path, case: str) -> Path:
    """Create the bad input of ``case`` under ``tmp``; return its path."""
    p = tmp / f"{case}.png"
    if case == "missing":
        return tmp / "does-not-exist.png"
    if case == "directory":
        d = tmp / "a-folder.png"
        d.mkdir()
        return d
    if case == "empty":
        p.write_bytes(b"")
    elif case == "truncated_png":
        p.write_bytes(_png(noise_image((200, 200)))[:300])
    elif case == "corrupt_png":
        data = bytearray(_png(noise_image((200, 200))))
        data[100:400] = bytes(300)  # zero a run inside the IDAT stream
        p.write_bytes(bytes(data))
    elif case in ("truncated_jpeg", "corrupt_jpeg"):
        p = tmp / f"{case}.jpg"
        data = _jpeg(noise_image((200, 200)))
        p.write_bytes(data[: len(data) // 3] if case == "truncated_jpeg"
                      else data[:20] + b"\xff\xd9" + bytes(200))
    elif case == "text_named_png":
        p.write_text("this is a text file, not a picture\n" * 20)
    elif case == "1x1":
        p.write_bytes(_png(np.zeros((1, 1), np.uint8)))
    elif case == "16x16":
        p.write_bytes(_png(noise_image((16, 16))))
    elif case == "all_black":
        p.write_bytes(_png(np.zeros((480, 640), np.uint8)))
    elif case == "all_white":
        p.write_bytes(_png(np.full((480, 640), 255, np.uint8)))
    elif case == "noise":
        p.write_bytes(_png(noise_image()))
    elif case == "smooth_gradient":
        p.write_bytes(_png(ramp_image()))
    else:
        raise AssertionError(case)
    return p


CASES = {  # case -> (error type, words the message must contain)
    "missing": (errors.InputNotFoundError, "no such file"),
    "directory": (errors.InputNotFoundError, "directory"),
    "empty": (errors.ImageDecodeError, "empty"),
    "truncated_png": (errors.ImageDecodeError, "image"),
    "corrupt_png": (errors.ImageDecodeError, "image"),
    "truncated_jpeg": (errors.ImageDecodeError, "image"),
    "corrupt_jpeg": (errors.ImageDecodeError, "image"),
    "text_named_png": (errors.ImageDecodeError, "not a readable image"),
    "1x1": (errors.ImageSizeError, "smaller"),
    "16x16": (errors.ImageSizeError, "smaller"),
    "all_black": (errors.NoFingerError, "all black"),
    "all_white": (errors.NoFingerError, "all white"),
    "noise": (errors.NoFingerError, "ridge"),
    "smooth_gradient": (errors.NoFingerError, "no "),
}
NEED_STAGES = {"noise", "smooth_gradient"}


def _check_cli_failure(capsys, out: Path, path: Path, err_type, words: str, code=None):
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert str(path) in lines[0] and words in lines[0], lines[0]
    if out.exists():
        assert sorted(os.listdir(out)) == ["errors.jsonl"], os.listdir(out)
        rec = json.loads((out / "errors.jsonl").read_text().splitlines()[-1])
        assert rec["error"] == err_type.__name__ and rec["image"] == str(path)
        assert rec["exit_code"] == err_type.exit_code


@pytest.mark.parametrize("case", [pytest.param(c, marks=needs_stages) if c in NEED_STAGES else c
                                  for c in CASES])
def test_bad_input_cli(tmp_path, capsys, case):
    err_type, words = CASES[case]
    path = _make(tmp_path, case)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    assert code == err_type.exit_code
    _check_cli_failure(capsys, out, path, err_type, words)


@pytest.mark.parametrize("case", [pytest.param(c, marks=needs_stages) if c in NEED_STAGES else c
                                  for c in CASES])
def test_bad_input_api_raises_project_error(tmp_path, case):
    import finger3d

    err_type, words = CASES[case]
    path = _make(tmp_path, case)
    with pytest.raises(err_type, match=words) as e:
        finger3d.reconstruct(path)
    assert str(path) in str(e.value)


def test_bad_arrays_api():
    import finger3d

    with pytest.raises(errors.ImageSizeError):
        finger3d.reconstruct(np.zeros((1, 1)))
    with pytest.raises(errors.NoFingerError, match="all black"):
        finger3d.reconstruct(np.zeros((480, 640), np.uint16))
    with pytest.raises(errors.NoFingerError, match="all white"):
        finger3d.reconstruct(np.ones((480, 640, 3), np.float32))
    with pytest.raises(errors.ImageDecodeError):
        finger3d.reconstruct(np.zeros((100, 100, 7)))


def test_megapixel_limit_is_configurable(tmp_path, capsys):
    path = tmp_path / "big.png"
    path.write_bytes(_png(noise_image((600, 800))))  # 0.48 MP
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--max-megapixels", "0.4"])
    assert code == errors.ImageSizeError.exit_code
    _check_cli_failure(capsys, out, path, errors.ImageSizeError, "above the limit of 0.4 MP")

    import finger3d

    cfg = finger3d.PipelineConfig(preprocess=finger3d.PreprocessConfig(max_megapixels=0.4))
    with pytest.raises(errors.ImageSizeError, match="above the limit"):
        finger3d.reconstruct(path, cfg)
    with pytest.raises(errors.ImageSizeError, match="above the limit"):
        finger3d.reconstruct(noise_image((600, 800)), cfg)
    assert finger3d.PreprocessConfig().max_megapixels == 50.0


def test_output_folder_not_writable(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    out = blocker / "out"  # cannot be created: its parent is a file (works as root too)
    code = main(["run", str(FINGER), "--out", str(out)])
    assert code == errors.OutputError.exit_code
    captured = capsys.readouterr()
    assert len(captured.err.strip().splitlines()) == 1 and str(out) in captured.err
    assert "not writable" in captured.err
    if os.geteuid() != 0:  # permission bits only bind a non-root user
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            assert main(["run", str(FINGER), "--out", str(ro)]) == errors.OutputError.exit_code
            assert os.listdir(ro) == []
        finally:
            ro.chmod(0o700)


def _corrupt_weights(tmp_path: Path) -> Path:
    w = tmp_path / "corrupt.pt"
    w.write_bytes(b"PK\x03\x04" + os.urandom(2000))  # looks like a zip, is not a torch file
    return w


def test_corrupt_weights_api(tmp_path):
    from finger3d.config import NetworkConfig
    from finger3d.pipeline import get_estimator

    w = _corrupt_weights(tmp_path)
    with pytest.raises(errors.WeightsError) as e:
        get_estimator(NetworkConfig(weights=w))
    assert str(w) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(errors.WeightsError, match="not found"):
        get_estimator(NetworkConfig(weights=tmp_path / "none.pt"))


@needs_stages
def test_corrupt_weights_cli(tmp_path, capsys):
    w = _corrupt_weights(tmp_path)
    out = tmp_path / "out"
    code = main(["run", str(FINGER), "--out", str(out), "--weights", str(w)])
    assert code == errors.WeightsError.exit_code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and str(w) in lines[0] and "Traceback" not in captured.err
    assert sorted(os.listdir(out)) == ["errors.jsonl"]


def test_batch_with_corrupt_weights_stops_before_any_image(tmp_path, capsys):
    w = _corrupt_weights(tmp_path)
    inp = tmp_path / "in"
    inp.mkdir()
    (inp / "a.png").write_bytes(_png(noise_image((100, 100))))
    out = tmp_path / "out"
    code = main(["batch", str(inp), "--out", str(out), "--weights", str(w), "--workers", "0",
                 "--no-progress"])
    assert code == errors.WeightsError.exit_code
    assert str(w) in capsys.readouterr().err
    assert not out.exists() or os.listdir(out) == []


def test_exit_codes_are_distinct():
    codes = [cls.exit_code for cls in (errors.ConfigError, errors.InputNotFoundError,
                                        errors.ImageDecodeError, errors.ImageSizeError,
                                        errors.NoFingerError, errors.OutputError,
                                        errors.WeightsError, errors.ProcessingError)]
    assert len(set(codes)) == len(codes) and 0 not in codes and 1 not in codes


@pytest.mark.parametrize("case", ["missing", "text_named_png", "16x16", "all_white"])
def test_real_command_prints_one_line_and_no_traceback(tmp_path, case):
    err_type, words = CASES[case]
    path = _make(tmp_path, case)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "finger3d.cli", "run", str(path), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == err_type.exit_code, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and words in proc.stderr and str(path) in proc.stderr
    assert proc.stdout == ""


def test_batch_output_folder_not_writable(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    inp = tmp_path / "in"
    inp.mkdir()
    (inp / "a.png").write_bytes(_png(noise_image((100, 100))))
    code = main(["batch", str(inp), "--out", str(blocker / "out"), "--workers", "0", "--no-progress"])
    assert code == errors.OutputError.exit_code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not writable" in err


def test_batch_missing_input(tmp_path, capsys):
    code = main(["batch", str(tmp_path / "nothing"), "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == errors.InputNotFoundError.exit_code
    assert "nothing" in capsys.readouterr().err
