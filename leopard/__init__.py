"""LEOPARD feedback studio: the `leopard` command and the launcher that knows every process."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("leopard")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"
