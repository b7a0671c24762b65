"""``python -m clog``: the same command line as the ``clog`` script."""

from clog.pipeline.cli import entry

if __name__ == "__main__":
    entry()
