"""The argument checks every boundary uses (``qdtraj_maniskill.core.validation``)."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.validation import QDInputError, check_choice, check_int, check_list, check_number, check_text


def test_check_choice_returns_a_known_name_and_lists_the_choices_otherwise():
    assert check_choice("box", ("uniform", "box"), name="orientation") == "box"
    for bad in ("sphere", None, 1, ""):
        with pytest.raises(QDInputError, match=r"orientation must be one of \('uniform', 'box'\), got"):
            check_choice(bad, ("uniform", "box"), name="orientation")
    # A mapping's keys are its choices.
    assert check_choice("ee", {"joint": 1, "ee": 2}, name="variant") == "ee"


def test_check_text_takes_non_empty_strings_and_none_only_when_optional():
    assert check_text("panda", name="robot") == "panda"
    assert check_text(None, name="partnet_dir", optional=True) is None
    with pytest.raises(QDInputError, match="robot must be a non-empty string, got ''"):
        check_text("", name="robot")
    with pytest.raises(QDInputError, match="robot must be a non-empty string, got None"):
        check_text(None, name="robot")
    with pytest.raises(QDInputError, match="partnet_dir must be a non-empty string or None, got 3"):
        check_text(3, name="partnet_dir", optional=True)


def test_check_list_returns_a_tuple_of_distinct_known_entries():
    assert check_list(["explore", "random"], name="selections", choices=("explore", "random")) == ("explore", "random")
    assert check_list(iter([3, 1]), name="seeds") == (3, 1)
    cases = [
        ("explore", "selections must be a list, got 'explore'"),
        (7, "selections must be a list, got 7"),
        ([], "selections must not be empty$"),
        (["random", "random"], r"selections has repeated entries: \['random', 'random'\]"),
        (["random", "greedy"], r"unknown selections \['greedy'\]; known: \['explore', 'random'\]"),
    ]
    for values, message in cases:
        with pytest.raises(QDInputError, match=message):
            check_list(values, name="selections", choices=("explore", "random"))
    with pytest.raises(QDInputError, match=r"tasks must not be empty \(None runs every task\)"):
        check_list((), name="tasks", empty_hint="None runs every task")


def test_every_check_raises_the_package_error_base():
    checks = [
        lambda: check_choice("x", ("y",), name="a"),
        lambda: check_text("", name="a"),
        lambda: check_list([], name="a"),
        lambda: check_int(True, name="a"),
        lambda: check_number(float("nan"), name="a", minimum=0.0),
    ]
    for check in checks:
        with pytest.raises(QDTrajError) as caught:
            check()
        assert isinstance(caught.value, ValueError)
