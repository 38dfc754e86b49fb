"""Run the balancebot command line from a checkout: ``python cli.py sim`` (= ``balancebot sim``)."""

from balancebot.cli.app import main

if __name__ == "__main__":
    main()
