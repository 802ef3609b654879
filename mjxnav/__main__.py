"""`python -m mjxnav`: the command line without the installed `mjxnav` script."""

from mjxnav.cli import main

if __name__ == '__main__':
  raise SystemExit(main())
