"""The process :func:`fibernet.sweep` runs a sweep in: reads the job (JSON) on stdin, runs it
through the library, and on failure writes ``Kind: message`` as the last line of stderr."""

import json
import sys


def main():
    job = json.loads(sys.stdin.read())
    from fibernet import _native

    try:
        _native.sweep(
            scene=job["scene"],
            out=job["out"],
            threads=job["threads"],
            shard=job["shard"],
            summary=job["summary"],
        )
    except (ValueError, OSError, RuntimeError) as e:
        kind = "OSError" if isinstance(e, OSError) else type(e).__name__
        sys.stderr.write(f"\n{kind}: {e}\n")
        sys.exit(2)


if __name__ == "__main__":
    main()
