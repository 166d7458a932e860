"""No Rust panic reaches Python as a PanicException: the guard turns it into a RuntimeError."""

import pytest

from crash_env import _core


def test_a_panic_inside_the_core_becomes_a_runtime_error_with_context():
    with pytest.raises(RuntimeError, match="internal error: panic self-test: deliberate panic") as e:
        _core._panic_self_test()
    # pyo3's PanicException derives from BaseException, not RuntimeError: this is not one.
    assert type(e.value) is RuntimeError
