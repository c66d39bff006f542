"""Run the hsmc benchmark suite (same as `hsmc bench`): python benchmarks/run.py [--json] [--quick]."""
import sys

from hsmc.bench import main

if __name__ == "__main__":
    main(json_out="--json" in sys.argv, quick="--quick" in sys.argv)
