"""The variable table: rows generated from Python (`variables_from`), errors, the GUID."""

from pathlib import Path

import pytest

from plumecosim.toolchain.model_table import ModelTableError, load_model_table, model_description_xml

MODELS = Path(__file__).resolve().parent.parent / "models"


def _table(tmp_path: Path, source: str) -> Path:
    path = tmp_path / "model.toml"
    path.write_text(
        f'[model]\nname = "M"\nvariables_from = ["{source}"]\n\n'
        '[[variable]]\nname = "y"\ncausality = "output"\nunit = "m"\n'
    )
    return path


def test_controller_parameters_come_from_the_casadi_source() -> None:
    from plumecosim.physics import controller

    table = load_model_table(MODELS / "controller" / "model.toml")
    for name, (default, _, _) in controller.PARAMETERS.items():
        assert table.variable(name).start == default and table.variable(name).causality == "parameter"
    assert "law_variant" in model_description_xml(table, [])


def test_bad_variables_from_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(
        ModelTableError, match=r"model.variables_from 'plumecosim.nothing:rows' cannot be used"
    ):
        load_model_table(_table(tmp_path, "plumecosim.nothing:rows"))


def test_guid_follows_generated_rows(tmp_path: Path, monkeypatch) -> None:
    from plumecosim.physics import controller

    path = _table(tmp_path, "plumecosim.physics.controller:parameter_rows")
    before = load_model_table(path).guid
    monkeypatch.setitem(controller.PARAMETERS, "k2", (12.0, "1/s", "tracking gain"))
    assert load_model_table(path).guid != before


@pytest.mark.parametrize(
    ("row", "message"),
    [
        (
            'type = "Real"\nitems = ["a"]\ncausality = "local"',
            r"variable 'v'.items: expected a list of names",
        ),
        (
            'type = "Integer"\nitems = ["a", "b"]\ncausality = "parameter"\nstart = "c"',
            r"start 'c' is not one",
        ),
        ('causality = "local"\ninitial = "exact"\nstart = 1.0', r"variable 'v'.initial: expected \"exact\""),
        (
            'causality = "output"\ninitial = "approx"\nstart = 1.0',
            r"variable 'v'.initial: expected \"exact\"",
        ),
    ],
)
def test_bad_enumeration_or_initial_is_one_line(tmp_path: Path, row: str, message: str) -> None:
    path = tmp_path / "model.toml"
    path.write_text(f'[model]\nname = "M"\n\n[[variable]]\nname = "v"\n{row}\n')
    with pytest.raises(ModelTableError, match=message):
        load_model_table(path)


def test_enumeration_and_exact_output_in_the_model_description() -> None:
    xml = model_description_xml(load_model_table(MODELS / "counter" / "model.toml"), [])
    assert '<Enumeration declaredType="Counter.level" start="1"/>' in xml  # start "low" -> 1
    assert '<Item name="high" value="3"/>' in xml
    steps = xml.split('name="steps"')[1].split("</ScalarVariable>")[0]
    assert 'initial="exact"' in steps and '<Integer start="0"/>' in steps


def test_model_cflags_are_read_and_checked(tmp_path: Path) -> None:
    assert load_model_table(MODELS / "plume" / "model.toml").cflags == ["-fopenmp"]
    path = tmp_path / "model.toml"
    path.write_text('[model]\nname = "M"\ncflags = "-fopenmp"\n')
    with pytest.raises(ModelTableError, match=r"model.cflags '-fopenmp': expected a list of compiler flags"):
        load_model_table(path)
