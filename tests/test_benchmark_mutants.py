"""The mutation benchmark stays usable: every mutant's text stands exactly once in its file.

A refactor that moves or rewrites mutated code must move the mutant with it; otherwise
``python -m benchmarks.mutants`` would silently test fewer mutants than it lists.
"""

from pathlib import Path

import pytest

from benchmarks.mutants import MUTANTS

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("mutant", MUTANTS, ids=lambda m: m.name)
def test_mutant_text_stands_once_in_its_file(mutant) -> None:
    source = (ROOT / mutant.path).read_text()
    assert source.count(mutant.old) == 1, f"{mutant.path}: {mutant.old!r}"
    for test in mutant.tests:
        assert (ROOT / test.split("::")[0]).is_file(), test
