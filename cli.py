#!/usr/bin/env python3
"""Run the spikeprof CLI from a checkout: `python cli.py --help` (same app as `spikeprof`)."""

from spikeprof.cli import main

if __name__ == "__main__":
    main()
