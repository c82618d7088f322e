"""``python -m appell.cli``: the command line (:func:`appell.cli.main`)."""

from appell.cli import main

main()
