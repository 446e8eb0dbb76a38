"""Long work as jobs: :mod:`server.jobs.manager` (queue, processes, cancel), :mod:`server.jobs.budget`
(what a job may cost), :mod:`server.jobs.guard` and :mod:`server.jobs.worker` (a job's process).

Nothing is imported here: a job's process imports :mod:`server.jobs.guard` first, and that
must not pull in numpy (see there).
"""
