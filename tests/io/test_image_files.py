"""Image files for the file commands: a file that is no image is one error of ours, and nothing else."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = """
import sys
from pathlib import Path
from caustic_ros.errors import ImageEncodingError
from caustic_ros.io.image_files import read_image
try:
    read_image(Path(sys.argv[1]))
except ImageEncodingError as exc:
    print(exc)
"""


def test_a_malformed_png_gives_our_one_line_and_nothing_from_opencv(tmp_path: Path) -> None:
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n" + b"not a chunk at all" * 4)
    # In a process of its own: OpenCV writes its messages to the process's stderr, not Python's.
    result = subprocess.run([sys.executable, "-c", SCRIPT, str(broken)], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == f"cannot read image {broken}: not an image OpenCV can decode"
    assert result.stderr == ""
