"""``python -m twip_fmu.cli``: the ``twip-fmu`` command."""

from twip_fmu.cli.main import main

raise SystemExit(main())
