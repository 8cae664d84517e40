"""python -m cli: the graspdb command."""

from cli.main import main

main()
