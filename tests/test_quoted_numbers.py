"""The numbers README.md and docs/ quote from the results are the results'
(analysis/quote.py), and every committed results JSON parses strictly."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "analysis"))

import quote  # noqa: E402


def test_every_quoted_block_matches_its_results_files():
    diffs = quote.Differences()
    assert diffs == [], "\n".join(
        f"{p.name}: {n}: quoted {q!r}, results give {g!r} (run python "
        "analysis/reproduce.py --text)" for p, n, q, g in diffs)


def test_every_quote_is_used_and_every_block_has_a_quote():
    used = {m.group(1) for path in quote.DOCS
            for m in quote.BLOCK.finditer(path.read_text())}
    assert used == set(quote.QUOTES)


def _scaled(factor):
    """A reader whose results have every float scaled by ``factor``."""
    def scale(x):
        if isinstance(x, dict):
            return {k: scale(v) for k, v in x.items()}
        if isinstance(x, list):
            return [scale(v) for v in x]
        return x * factor if isinstance(x, float) else x
    return lambda relative: scale(quote.ReadResult(relative))


@pytest.mark.parametrize("name", sorted(quote.QUOTES))
def test_a_changed_result_changes_its_quote(name):
    assert quote.QUOTES[name](_scaled(1.37)) != \
        quote.QUOTES[name](quote.ReadResult)


def test_a_changed_text_is_reported(tmp_path):
    doc = tmp_path / "doc.md"
    good = quote.Render("x <!-- results:paper_uam.times -->?<!-- /results -->")
    doc.write_text(good)
    assert quote.Differences(docs=[doc]) == []
    doc.write_text(good.replace("–", "–1"))
    (found,) = quote.Differences(docs=[doc])
    assert found[1] == "paper_uam.times"
    with pytest.raises(KeyError, match="nonesuch"):
        quote.Render("<!-- results:nonesuch -->1<!-- /results -->")


def test_fine_step_agreement_against_hand_values():
    sys.path.insert(0, str(ROOT / "analysis"))
    from station_characterization import Agreement
    a = Agreement({"x": 1.0, "y": 0.0, "z": -2.0},
                  {"x": 1.001, "y": 0.0, "z": -2.0})
    assert a["relative_difference"] == pytest.approx(
        {"x": 0.001 / 1.001, "y": 0.0, "z": 0.0})
    assert a["digits"] == 3


def _strict(text):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")
    return json.loads(text, parse_constant=refuse)


def test_every_committed_results_json_parses_strictly():
    files = subprocess.run(["git", "ls-files", "analysis/results/*.json",
                            "analysis/results/**/*.json"], cwd=ROOT,
                           check=True, capture_output=True,
                           text=True).stdout.split()
    assert len(files) > 20
    loose = []
    for f in files:
        try:
            _strict((ROOT / f).read_text())
        except ValueError as e:
            loose.append(f"{f}: {e}")
    assert loose == []
