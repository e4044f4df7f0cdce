"""``python -m sarob_audit.cli``: the same as the ``sarob-audit`` command."""

from sarob_audit.cli.app import main

main()
