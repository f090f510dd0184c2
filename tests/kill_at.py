"""``python tests/kill_at.py SIGKILL|SIGTERM ROWS zone-arguments...``: runs ``zone`` in this
process and sends itself the signal the moment the run has written ``ROWS`` metrics rows
(counted over the run's whole log, so a resumed run counts its earlier rows too).

SIGKILL then lands after that update's row and before its checkpoint, the worst moment for a
resume (the log runs past the last checkpoint); SIGTERM is answered by zone's own handler at the
chunk's end. The signal is real and the process dies as it would under a scheduler's kill: only
the moment is chosen, so a test is deterministic."""

import os
import signal
import sys

from zone import cli
from zone.run import files


def main() -> int:
    moment, rows, args = signal.Signals[sys.argv[1]], int(sys.argv[2]), sys.argv[3:]
    append = files.MetricsLog.append

    def append_then_signal(log, new_rows):
        append(log, new_rows)
        if log.path.name == files.METRICS_NAME and len(log.read()) >= rows:
            os.kill(os.getpid(), moment)

    files.MetricsLog.append = append_then_signal
    return cli.main(args)


if __name__ == "__main__":
    sys.exit(main())
