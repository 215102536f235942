"""Shared checks of the ``rabrl`` command line's output, for the CLI tests."""


def one_error_line(capsys, command):
    """The single stderr line ``rabrl COMMAND: error: ...`` of the last command run."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"rabrl {command}: error: ")
    return err[0]
