"""docs/paper.md and the code hold the same published numbers.

The tables of docs/paper.md are the paper's Tables 1 and 3–6 as printed; `tuning.paper` holds
Tables 3–6 for the other tests, and configs/paper.toml holds Table 1. Both sides are the same
decimal strings, so they are compared exactly (as decimals, with thousands separators removed).
"""

import re
import tomllib
from decimal import Decimal
from pathlib import Path

import pytest

from tuning.paper import TABLE3, TABLE4, TABLE5, TABLE6

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "paper.md"

# the paper's row and column labels (docs/paper.md) -> the config's controller names (tuning.paper)
NAMES = {
    "P": "P",
    "PI (Z-N)": "PI(ZN)",
    "PI (T-L)": "PI(TL)",
    "PID (Z-N)": "PID(ZN)",
    "PID (Z-N)\\*": "PID(TL)",  # printed "PID (Z-N)" a second time; it is PID (T-L)
    "PID (T-L)": "PID(TL)",
    "PID (OPT)": "PID(OPT)",
    "IMC": "IMC",
}
CRITERIA = ("ISE", "IAE", "ITSE", "ITAE")


def tables(text: str) -> dict[str, list[list[str]]]:
    """The first markdown table under each ``### Table N`` heading, as rows of cells."""
    out: dict[str, list[list[str]]] = {}
    current = None
    for line in text.splitlines():
        heading = re.match(r"^#+\s*Table (\d+)\b", line)
        if heading:
            current = heading.group(1)
            continue
        if current and line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r":?-+:?", c) for c in cells):  # the separator row
                out.setdefault(current, []).append(cells)
        elif current and current in out:
            current = None  # the table ended
    return out


@pytest.fixture(scope="module")
def doc():
    return tables(DOC.read_text(encoding="utf-8"))


def number(cell: str, absent: str) -> Decimal | None:
    """A published cell: ``absent`` is a missing value, otherwise a decimal like 98,500."""
    if cell == absent:
        return None
    assert re.fullmatch(r"\d{1,3}(,\d{3})*(\.\d+)?|\d+(\.\d+)?", cell), cell
    return Decimal(cell.replace(",", ""))


def same(cell: Decimal | None, value: float | int | None) -> bool:
    # exact: repr gives the shortest decimal string of the float, the one tuning/paper.py spells
    if cell is None or value is None:
        return cell is None and value is None
    return cell == Decimal(repr(value))


def test_every_table_is_on_the_page(doc):
    assert set(doc) >= {"1", "3", "4", "5", "6"}


def test_table3_gains(doc):
    header, *rows = doc["3"]
    assert header[1:] == ["Kc (N/m)", "τI (s)", "τD (s)"]
    assert [r[0] for r in rows] == list(TABLE3)
    for name, *cells in rows:
        for cell, value in zip(cells, TABLE3[name], strict=True):
            assert same(number(cell, "-"), value), (name, cell, value)


def test_table4_step_metrics(doc):
    _, *rows = doc["4"]
    seen = set()
    for label, *cells in rows:
        published = [number(c, "--") for c in cells]
        # tuning.paper gives PID(OPT)'s row for both of the config's PID(OPT) controllers
        names = [NAMES[label]] + (["PID(OPT) N=100"] if label == "PID (OPT)" else [])
        for name in names:
            assert len(published) == len(TABLE4[name])
            for cell, value in zip(published, TABLE4[name], strict=True):
                assert same(cell, value), (name, cell, value)
            seen.add(name)
    assert seen == set(TABLE4)


@pytest.mark.parametrize(("key", "table"), [("5", TABLE5), ("6", TABLE6)])
def test_tables5_6_integrals(doc, key, table):
    header, *rows = doc[key]
    names = [NAMES[label] for label in header[1:]]
    assert sorted(names) == sorted(table)  # every controller once, the 5th column included
    assert [r[0].split()[0] for r in rows] == list(CRITERIA)
    for i, (_, *cells) in enumerate(rows):
        for name, cell in zip(names, cells, strict=True):
            assert same(number(cell, "-"), table[name][i]), (key, name, CRITERIA[i], cell)


def test_table1_is_the_config_plant(doc):
    # Table 1 of docs/paper.md against [plant] of configs/paper.toml, exactly
    plant = tomllib.loads((ROOT / "configs" / "paper.toml").read_text(encoding="utf-8"))["plant"]
    keys = {"Ms": "ms", "Mus": "mus", "Cs": "cs", "Ks": "ks", "Kus": "kus"}
    units = {"Ms": "kg", "Mus": "kg", "Cs": "N·s/m", "Ks": "N/m", "Kus": "N/m"}
    _, *rows = doc["1"]
    assert [r[0] for r in rows] == list(keys)
    for name, value, unit in rows:
        assert number(value, "-") == Decimal(repr(plant[keys[name]])), name
        assert unit == units[name]


def test_parser_reads_a_table_and_ignores_what_follows():
    text = "### Table 9: x\n\n| a | b |\n|---|---|\n| 1 | 2,000 |\n\nprose | not a row\n| c |\n"
    assert tables(text) == {"9": [["a", "b"], ["1", "2,000"]]}
    assert number("2,000", "-") == Decimal(2000)
    with pytest.raises(AssertionError):
        number("2.0e3", "-")  # not a published spelling
