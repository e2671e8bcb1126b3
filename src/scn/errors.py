"""The one exception type the CLI turns into a one-line message and exit code 2."""


class ScnError(Exception):
    """Bad user input or a missing optional dependency; the message says what is accepted.

    Not a ValueError: argument parsers (tyro) wrap ValueErrors raised while they build configs in
    their own multi-line report, and this one must reach the CLI's one-line handler as it is.
    """


def require(module: str, extra: str, what: str) -> None:
    """Import ``module`` or raise a ScnError naming the pip extra that provides it.

    Args:
        module: importable module name, e.g. ``"mujoco"``.
        extra: the ``scn`` extra that installs it, e.g. ``"mujoco"``.
        what: what needs it, for the message, e.g. ``"HalfCheetah-v5"``.
    """
    import importlib

    try:
        importlib.import_module(module)
    except ImportError as e:
        raise ScnError(
            f"{what} needs the optional dependency '{module}', which is not installed: "
            f"pip install 'scn[{extra}]'"
        ) from e
