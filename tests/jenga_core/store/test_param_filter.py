"""``KEY=VALUE`` run filters, as the CLI and the API both read them."""

from __future__ import annotations

import pytest

from jenga_core.store.param_filter import parse_param_filter


def test_a_filter_reads_its_value_as_json_else_as_text() -> None:
    assert parse_param_filter("config.max_pushes=8") == ("config.max_pushes", 8)
    assert parse_param_filter("expected_max=true") == ("expected_max", True)
    assert parse_param_filter("model=shipped") == ("model", "shipped")
    assert parse_param_filter("note=a=b") == ("note", "a=b")  # the first = splits
    assert parse_param_filter("seed=") == ("seed", "")


@pytest.mark.parametrize("text", ["seed", "=3", ""])
def test_a_filter_without_a_key_and_an_equals_sign_is_refused(text: str) -> None:
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        parse_param_filter(text)
