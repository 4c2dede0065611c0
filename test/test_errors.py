"""One exception family: every project error is an IpcLmiError and the fitting built-in type."""
from __future__ import annotations

from ipc_lmi import errors
import pytest

BUILT_IN = {
    errors.ConfigError: ValueError, errors.DesignInputError: ValueError,
    errors.DesignInfeasibleError: RuntimeError, errors.SolverFailureError: RuntimeError,
    errors.GainRejectedError: ValueError, errors.BagError: ValueError,
    errors.SignalError: ValueError, errors.NodeTimeoutError: TimeoutError,
    errors.ProcessError: RuntimeError,
}


def test_every_error_class_is_listed() -> None:
    defined = {value for value in vars(errors).values()
               if isinstance(value, type) and issubclass(value, errors.IpcLmiError)}
    assert defined - {errors.IpcLmiError} == set(BUILT_IN)


@pytest.mark.parametrize('error, built_in', BUILT_IN.items(), ids=lambda v: v.__name__)
def test_each_error_is_caught_as_the_project_and_the_built_in_type(error, built_in) -> None:
    with pytest.raises(errors.IpcLmiError) as caught:
        raise error('reason')
    assert isinstance(caught.value, built_in)
    assert str(caught.value) == 'reason'
