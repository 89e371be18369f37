"""mi_lib.cli.user_errors: the commands' one error convention (user error: one stderr line and exit 2; bugs keep
their traceback; a command's own exit codes pass through)."""
import pytest

from mi_lib.lessons import course
from mi_lib.experiments import demo, own_room, scale_report, upper_bound
from mi_lib.evaluate import predict
from mi_lib.checkpoint import CheckpointError, NonFiniteWeights
from mi_lib.cli import EXIT_USER_ERROR, USER_ERRORS, user_errors
from mi_lib.losses import NonFiniteLoss


def _raising(exc):
    @user_errors
    def main(argv=None) -> int:
        """A command's main."""
        if exc is not None:
            raise exc
        return int(argv[0]) if argv else 0
    return main


@pytest.mark.parametrize("exc", [ValueError("bad --size"), FileNotFoundError("no such file: x.png"),
                                 PermissionError("out/ is read-only"), OSError(28, "No space left on device"),
                                 CheckpointError("missing keys: depth.0"), NonFiniteLoss("loss is nan at step 3"),
                                 NonFiniteWeights("nan in encoder.conv1")])
def test_a_user_error_is_one_stderr_line_and_exit_2(exc, capsys):
    assert _raising(exc)(["1"]) == EXIT_USER_ERROR == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"error: {exc}\n"


@pytest.mark.parametrize("exc", [RuntimeError("a bug"), KeyError("step"), TypeError("a bug"), KeyboardInterrupt()])
def test_other_exceptions_pass_through(exc, capsys):
    assert not isinstance(exc, USER_ERRORS)
    with pytest.raises(type(exc)):
        _raising(exc)([])
    assert capsys.readouterr().err == ""


def test_argparse_exit_and_the_commands_own_codes_pass_through(capsys):
    assert _raising(None)(["3"]) == 3 and _raising(None)(["130"]) == 130 and _raising(None)() == 0
    with pytest.raises(SystemExit):  # argparse's own exit 2 for a bad command line is not swallowed
        _raising(SystemExit(2))([])
    assert _raising(None).__doc__ == "A command's main."  # functools.wraps: --help and pydoc still read it


@pytest.mark.parametrize("module", [course, demo, own_room, predict, scale_report, upper_bound])
def test_the_commands_use_it(module):
    assert module.main.__wrapped__.__module__ == module.__name__  # the decorated main, not a local try/except


@pytest.mark.parametrize("module, argv, message", [
    (course, ["student", "--src", "{tmp}/none", "--out", "{tmp}/out"], "no course notebooks"),
    (scale_report, ["--checkpoint", "{tmp}/missing.pt"], "checkpoint not found"),
    (predict, ["{tmp}/missing.png", "--checkpoint", "{tmp}/missing.pt"], "checkpoint not found")])
def test_a_command_reports_a_missing_file_in_one_line(module, argv, message, tmp_path, capsys):
    assert module.main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith(f"error: {message}") and err.count("\n") == 1, err
