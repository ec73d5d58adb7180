"""The identity check's comparison: bitwise, per field and case (the evaluations themselves are not run here)."""

import torch

from benchmarks import identity_check


def _case(fitness):
    return {
        "genotypes": torch.zeros(2, 7),
        "fitness": torch.tensor(fitness, dtype=torch.float32),
        "success": torch.tensor([True, False]),
    }


def test_bitwise_equal_tells_bits_dtypes_and_shapes_apart():
    nan = torch.tensor([float("nan")])
    assert identity_check.bitwise_equal(nan, nan.clone())
    assert not identity_check.bitwise_equal(torch.tensor([0.0]), torch.tensor([-0.0]))
    assert not identity_check.bitwise_equal(torch.tensor([1.0]), torch.tensor([1.0], dtype=torch.float64))
    assert not identity_check.bitwise_equal(torch.zeros(2), torch.zeros(1, 2))
    assert identity_check.bitwise_equal(torch.zeros(0, 7), torch.zeros(0, 7))


def test_compare_names_the_field_and_case_that_differ(tmp_path, capsys):
    a = {"box|panda|adaptive": _case([0.5, 0.0]), "box|panda|vatmart": _case([0.1, 0.2])}
    b = {"box|panda|adaptive": _case([0.5, 0.0]), "box|panda|vatmart": _case([0.1, 0.2 + 1e-7])}
    for name, cases in (("a.pt", a), ("b.pt", b), ("same.pt", a)):
        torch.save({"format": identity_check.FORMAT, "cases": cases}, tmp_path / name)
    differing, only = identity_check.compare_cases(a, b)
    assert differing == {"fitness": ["box|panda|vatmart"], "genotypes": [], "success": []} and only == []

    assert identity_check.main(["compare", str(tmp_path / "a.pt"), str(tmp_path / "b.pt")]) == 1
    assert "DIFFERS in box|panda|vatmart" in capsys.readouterr().out
    assert identity_check.main(["compare", str(tmp_path / "a.pt"), str(tmp_path / "same.pt")]) == 0
    assert "all fields bitwise equal" in capsys.readouterr().out


def test_a_case_in_one_file_only_is_reported():
    differing, only = identity_check.compare_cases(
        {"x": _case([0.0, 0.0])}, {"x": _case([0.0, 0.0]), "y": _case([0.0, 0.0])}
    )
    assert only == ["y"] and not any(differing.values())
