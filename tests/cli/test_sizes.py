"""Image sizes on the command line: one parser for every command."""

from __future__ import annotations

import argparse

import pytest

from caustic_ros.cli.sizes import image_size, image_sizes


def test_sizes_parse_single_and_lists() -> None:
    assert image_size("640x480") == (640, 480)
    assert image_size(" 1280X960 ") == (1280, 960)
    assert image_sizes("640x480,1280x960") == [(640, 480), (1280, 960)]


@pytest.mark.parametrize("text", ["640", "640x", "axb", "640x480x3", "8x480", "640x0", "-640x480"])
def test_bad_sizes_are_usage_errors(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        image_size(text)


def test_a_bad_size_is_one_usage_error_line(cli) -> None:
    result = cli("eval", "--size", "640by480")
    assert result.returncode == 2
    assert "size must be WIDTHxHEIGHT" in result.stderr and "Traceback" not in result.stderr
