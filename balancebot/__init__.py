"""balancebot: balance assistance with a mobile collaborative robot."""

__version__ = "0.1.0"
