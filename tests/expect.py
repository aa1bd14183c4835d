"""What the tests expect of a command that must refuse its input."""

from varigain.app.cli import main


def exit_2(args, sets, capsys, message, out):
    """``varigain ARGS --set S...`` exits 2, names ``message`` on stderr without a traceback,
    and leaves no results folder ``out``."""
    for s in sets:
        args = [*args, "--set", s]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not out.exists()
