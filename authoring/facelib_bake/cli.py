"""The `facelib-bake` command group.

Exit codes (every subcommand): 0 ok, 1 findings of severity error, 2 usage error or
unreadable input. Human output goes to stderr; `--json` writes machine-readable output to
stdout. Subcommands live one per file in `commands/` and are imported only when used.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys

import click

from .errors import EXIT_USAGE, FaceLibError

# command name -> module in facelib_bake.commands (each exports `cli`, a click.Command)
COMMANDS = {
    "validate": "validate",
    "unwrap": "unwrap",
    "bake": "bake",
    "check": "check",
    "muscles": "muscles",
    "preview": "preview",
    "demo-face": "demo_face",
    "track": "track",
    "speak": "speak",
    "open": "open",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(n for n, m in COMMANDS.items()
                      if importlib.util.find_spec(f"facelib_bake.commands.{m}") is not None)

    def get_command(self, ctx, name):
        mod = COMMANDS.get(name)
        if mod is None or importlib.util.find_spec(f"facelib_bake.commands.{mod}") is None:
            return None
        return importlib.import_module(f"facelib_bake.commands.{mod}").cli


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="facelib-bake")
def cli():
    """Check face meshes, place FACS muscles and bake FaceLib packages."""


def main(argv=None):
    """Entry point: maps errors to exit codes, never shows a traceback. argv None: the process's
    own command line (the `facelib-bake` script, python -m facelib_bake.cli), whose end follows."""
    rc = _run(argv)
    if argv is None:
        _before_exit()
    return rc


def _before_exit() -> None:
    """The process ends next: its objects are moved out of the garbage collector's sight
    (gc.freeze, after one collection so pending finalizers run as before). The interpreter's
    exit would otherwise collect every module's cycles, walking all the bake imported and made:
    ~0.4 s of an ICT bake's wall; the OS takes the memory back either way."""
    import gc
    gc.collect()
    gc.freeze()


def _run(argv):
    try:
        rv = cli.main(args=argv, standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("Aborted.", err=True)
        return 130
    except click.ClickException as e:
        e.show()
        return EXIT_USAGE if isinstance(e, click.UsageError) else e.exit_code
    except FaceLibError as e:
        click.echo(f"error: {e}", err=True)
        return e.exit_code
    except KeyboardInterrupt:
        click.echo("Interrupted.", err=True)
        return 130
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":
    sys.exit(main())
