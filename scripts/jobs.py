"""Running a table script's independent `ccp` sessions on every core (issue 20).

The table scripts (learn_table.py, phase_table.py, population_study.py) import this from
their own directory. `--jobs N` (or `--jobs=N`) anywhere on their command line sets how many
sessions run at once; the default is os.cpu_count(), and `--jobs 1` runs them one after the
other as before. Each session is its own `ccp` process, so a thread per running session is
enough (the threads only wait for their subprocess). Results come back in the order the work
was listed, so a script prints the same table whatever the number of jobs."""
import os
import sys
from concurrent.futures import ThreadPoolExecutor


def split_jobs(argv):
    """(jobs, the other arguments) of a script's command line (without argv[0])."""
    jobs, rest, args = os.cpu_count() or 1, [], iter(argv)
    for a in args:
        if a == "--jobs" or a.startswith("--jobs="):
            value = a[len("--jobs="):] if "=" in a else next(args, "")
            if not value.isdigit() or int(value) < 1:
                sys.exit(f"--jobs: {value!r} is not a number of jobs (expected an integer >= 1)")
            jobs = int(value)
        else:
            rest.append(a)
    return jobs, rest


JOBS, ARGS = split_jobs(sys.argv[1:])


def pool():
    """The pool the script submits its sessions to (JOBS at a time)."""
    return ThreadPoolExecutor(max_workers=JOBS)


def run_all(tasks):
    """Calls every function of `tasks` (no arguments), JOBS at a time; their results in order."""
    with pool() as p:
        futures = [p.submit(t) for t in tasks]
        return [f.result() for f in futures]
