"""Unit tests of :mod:`sysid._io`, the bounded reader of every user file of the physics layer.

Each refusal must be one line naming the file and the limit, raised before anything can block
(a FIFO) or grow without end (``/dev/zero``, a gzip bomb, a deeply nested YAML document).
"""

from __future__ import annotations

import gzip
import os
import threading
import zlib
from pathlib import Path

import pytest

from sysid import ConfigError, InputError
from sysid._io import (MAX_YAML_DEPTH, gunzip_bounded, load_yaml, read_bytes, read_text, yaml_depth)

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")


def _message(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg
    return msg


def test_regular_file_is_read_whole(tmp_path):
    p = tmp_path / "a.yaml"
    p.write_bytes(b"leg:\n  x: 1\n")
    assert read_bytes(p) == b"leg:\n  x: 1\n"
    assert read_text(p) == "leg:\n  x: 1\n"
    assert load_yaml(p) == {"leg": {"x": 1}}


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(InputError) as info:
        read_bytes(tmp_path / "nope.yaml", "config")
    assert _message(info) == f"{tmp_path / 'nope.yaml'}: cannot read config (No such file or directory)"


@needs_fifo
def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "c.yaml"
    os.mkfifo(fifo)
    result: dict = {}

    def attempt():
        try:
            read_bytes(fifo, "config")
        except InputError as exc:
            result["msg"] = str(exc)

    th = threading.Thread(target=attempt, daemon=True)
    th.start()
    th.join(20)
    if th.is_alive():                       # it blocked in open(): unblock it by opening the writer end
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        pytest.fail("read_bytes blocked on a FIFO")
    assert result["msg"] == f"{fifo}: config is a FIFO, not a regular file"


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_dev_zero_is_refused():
    with pytest.raises(ConfigError) as info:
        read_bytes("/dev/zero", "config", error=ConfigError)
    assert _message(info) == "/dev/zero: config is a character device, not a regular file"


def test_directory_is_refused(tmp_path):
    with pytest.raises(InputError, match=r": manifest is a directory, not a regular file$"):
        read_bytes(tmp_path, "manifest")


def test_size_limit_is_checked_before_reading(tmp_path):
    p = tmp_path / "big.yaml"
    p.write_bytes(b"#" * 2049)
    assert read_bytes(p, max_bytes=2049) == b"#" * 2049
    with pytest.raises(InputError) as info:
        read_bytes(p, "config", max_bytes=2048)
    assert _message(info) == f"{p}: config is 2 kiB, over the limit of 2 kiB"
    with pytest.raises(InputError, match="over the limit of 1 kiB"):
        read_text(p, max_bytes=1024)


def test_gunzip_refuses_a_bomb_while_expanding():
    bomb = gzip.compress(b"\0" * (8 * 2**20), mtime=0)      # 8 MiB of zeros in ~8 kB
    assert len(bomb) < 20_000
    with pytest.raises(InputError) as info:
        gunzip_bounded(bomb, "t.csv.gz", max_bytes=2**20)
    assert _message(info) == "t.csv.gz: gzip data expands beyond the limit of 1 MiB"
    assert len(gunzip_bounded(bomb, "t.csv.gz", max_bytes=8 * 2**20)) == 8 * 2**20


def test_gunzip_reads_every_member_of_a_multi_member_stream():
    data = gzip.compress(b"t_s,theta_rad\n", mtime=0) + gzip.compress(b"0,1\n", mtime=0) + gzip.compress(b"1,2\n")
    assert gunzip_bounded(data, "t.csv.gz") == b"t_s,theta_rad\n0,1\n1,2\n"
    assert gzip.decompress(data) == gunzip_bounded(data, "t.csv.gz")
    # the bound covers all members together, and names the limit as given
    with pytest.raises(InputError, match="expands beyond the limit of 20 bytes$"):
        gunzip_bounded(data, "t.csv.gz", max_bytes=20)
    # many members are read one after the other, not by recursion
    many = gzip.compress(b"x", mtime=0) * 5000
    assert gunzip_bounded(many, "t.csv.gz") == b"x" * 5000
    # zero padding after the last member is allowed (as by gzip(1)); other trailing bytes are not
    assert gunzip_bounded(data + b"\0" * 10, "t.csv.gz") == b"t_s,theta_rad\n0,1\n1,2\n"
    with pytest.raises(InputError, match=r"not a valid gzip file \(trailing garbage after a gzip member\)$"):
        gunzip_bounded(data + b"junk", "t.csv.gz")


@pytest.mark.parametrize("data, why", [
    (b"", "empty"),
    (b"garbage", "no gzip header: it starts with b'ga'"),
    (gzip.compress(b"0,1\n" * 1000)[:-30], "the compressed stream ends early"),
])
def test_invalid_gzip_is_one_line(data, why):
    with pytest.raises(InputError) as info:
        gunzip_bounded(data, "t.csv.gz")
    assert _message(info) == f"t.csv.gz: not a valid gzip file ({why})"


def test_corrupt_gzip_body_is_one_line():
    good = bytearray(gzip.compress(b"0,1\n" * 1000, mtime=0))
    good[12:20] = b"\xff" * 8                               # damage the deflate stream after the header
    with pytest.raises(InputError, match=r"^t\.csv\.gz: not a valid gzip file \("):
        gunzip_bounded(bytes(good), "t.csv.gz")
    assert zlib.error  # the zlib failure itself never escapes


def test_non_utf8_text_names_its_line(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_bytes(b"leg:\n  x: 1\n  y: caf\xe9\n")
    with pytest.raises(ConfigError) as info:
        read_text(p, "config", error=ConfigError)
    assert _message(info) == f"{p}: config is not UTF-8 text (byte 0xe9 on line 3)"
    with pytest.raises(ConfigError, match="line 3"):
        load_yaml(p, "config", error=ConfigError)


def test_utf8_bom_is_dropped(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_bytes(b"\xef\xbb\xbfa: 1\n")
    assert load_yaml(p) == {"a": 1}


@pytest.mark.parametrize("depth", [MAX_YAML_DEPTH + 1, 5000])
def test_flow_style_nesting_is_refused(tmp_path, depth):
    p = tmp_path / "deep.yaml"
    p.write_text("a: " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(InputError) as info:
        load_yaml(p, "config")
    assert _message(info) == f"{p}: config nests deeper than {MAX_YAML_DEPTH} levels"


def test_block_style_nesting_is_refused(tmp_path):
    p = tmp_path / "deep.yaml"
    n = MAX_YAML_DEPTH + 3
    p.write_text("".join("  " * k + f"k{k}:\n" for k in range(n)) + "  " * n + "1\n")
    with pytest.raises(InputError) as info:
        load_yaml(p, "config")
    assert _message(info) == f"{p}: config nests deeper than {MAX_YAML_DEPTH} levels"


def test_nesting_at_the_limit_and_brackets_in_strings_are_accepted(tmp_path):
    p = tmp_path / "ok.yaml"
    d = MAX_YAML_DEPTH - 1                                  # the top-level mapping is one level
    p.write_text("a: " + "[" * d + "1" + "]" * d + "\nb: '" + "[" * 100 + "'  # " + "{" * 100 + "\n")
    data = load_yaml(p)
    assert yaml_depth(data, MAX_YAML_DEPTH) == MAX_YAML_DEPTH and data["b"] == "[" * 100


def test_yaml_syntax_error_names_its_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("leg:\n  x: 1\n  y: [1, 2\nflexor: {}\n")
    with pytest.raises(ConfigError) as info:
        load_yaml(p, "config", error=ConfigError)
    msg = _message(info)
    assert msg.startswith(f"{p}: invalid YAML at line ") and "line 4" in msg


def test_yaml_depth_counts_mappings_and_lists():
    assert yaml_depth(1, 10) == 0
    assert yaml_depth({"a": [1, {"b": 2}]}, 10) == 3
    assert yaml_depth([[[[]]]], 2) == 3                     # counted only up to limit + 1


def test_error_type_is_the_callers(tmp_path):
    with pytest.raises(ConfigError):
        read_bytes(Path(tmp_path / "none"), error=ConfigError)
