"""Build dist/TWIP.fmu (see ``python build_fmu.py --help``)."""

from twip_fmu.build import main

if __name__ == "__main__":
    raise SystemExit(main())
