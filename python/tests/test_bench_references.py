"""The reference side of `plannable bench encoder` says, in one sentence and
with exit status 3 (which the Rust side prints alone), which of its packages
is missing and the command that installs them."""

import pytest

from plannable_tools import bench_encoder


def test_a_missing_reference_package_is_one_sentence_naming_the_fix(monkeypatch, capsys):
    monkeypatch.setattr(bench_encoder, "REFERENCE_PACKAGES", ("json", "no_such_package_for_plannable"))
    assert bench_encoder.missing_packages() == ["no_such_package_for_plannable"]
    with pytest.raises(SystemExit) as exit:
        bench_encoder.hf()
    assert exit.value.code == bench_encoder.MISSING_PACKAGES_EXIT == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "no_such_package_for_plannable" in err and "make bench-setup" in err
