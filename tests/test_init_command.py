"""`bondcal init` never replaces a file of the user's where an example curve goes."""

import pytest

from bondcal.cli import main


@pytest.mark.parametrize("force", [False, True])
def test_init_never_overwrites_a_lab_export_named_as_an_example_curve(tmp_path, capsys, force):
    """Bluehill names its raw data Specimen_RawData_1.csv, as the example does: init used to copy
    the synthetic curve over the user's measurement, with or without --force."""
    own = tmp_path / "study" / "tests" / "Specimen_RawData_1.csv"
    own.parent.mkdir(parents=True)
    own.write_text("Extension (mm),Load (N)\n0,0\n0.1,5\n")
    assert main(["init", str(tmp_path / "study")] + (["--force"] if force else [])) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(own) in err and "not one of bondcal's example curves" in err
    assert own.read_text() == "Extension (mm),Load (N)\n0,0\n0.1,5\n"
    assert sorted(p.name for p in (tmp_path / "study").rglob("*")) == ["Specimen_RawData_1.csv", "tests"]


def test_init_force_rewrites_its_own_example_curves(tmp_path, capsys):
    """An example curve written by an earlier init (SYNTHETIC at its top) may be rewritten."""
    d = tmp_path / "study"
    assert main(["init", str(d)]) == 0
    curve = sorted((d / "tests").iterdir())[0]
    text = curve.read_bytes()
    curve.write_bytes(text.replace(b"0.00000", b"0.00001", 1))  # an older release's copy
    assert main(["init", str(d), "--force"]) == 0
    assert curve.read_bytes() == text
