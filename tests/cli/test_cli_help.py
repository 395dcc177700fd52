"""``--help`` says what each command writes, and nothing the package does not do."""

from __future__ import annotations

import pytest

from caustic_ros.cli import build_parser


def subcommand_parsers() -> dict:
    parser = build_parser()
    return next(action for action in parser._actions if action.__class__.__name__ == "_SubParsersAction").choices


def test_the_top_level_description_promises_only_what_exists():
    description = build_parser().description.lower()
    for missing in ("light field", "gain", "flatten"):
        assert missing not in description
    commands = subcommand_parsers()
    for named in ("(run)", "(replay)", "(mask)", "(correct)", "(synth,"):
        assert named in description and named.strip("(),") in commands


@pytest.mark.parametrize("command, says", [
    ("mask", ("<stem>_mask.png", "255 = caustic", "Example: caustic-ros mask")),
    ("synth", ("manifest.json", "--bag", "Examples: caustic-ros synth")),
])
def test_mask_and_synth_describe_what_they_write_with_an_example(command, says):
    parser = subcommand_parsers()[command]
    assert parser.description and all(text in parser.description for text in says)
    undocumented = [action.dest for action in parser._actions if not action.help]
    assert undocumented == []
