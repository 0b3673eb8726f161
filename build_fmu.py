"""Build dist/TWIP.fmu, or with --native dist/TWIP_native.fmu (see --help)."""

import sys

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--native" in argv:
        from twip_fmu.build.native.build import main as native_main

        raise SystemExit(native_main([a for a in argv if a != "--native"]))
    from twip_fmu.build.fmu import main

    raise SystemExit(main(argv))
