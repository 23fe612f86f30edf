"""`python -m sphcli ...`: the same as the `sphcli` command (the sweep runs members so)."""
from sphcli.cli import main

main()
