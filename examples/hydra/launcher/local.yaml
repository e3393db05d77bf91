# Local processes through Hydra's joblib launcher: `python <app>.py -m ...` runs n_jobs jobs of the
# sweep at once on this machine; each app then uses at most (its CPUs // n_jobs) threads
# (torchrl_dadp.runtime.threads_per_job), so 2 jobs on 2 cores run at 1 thread each.
#   hydra.launcher.n_jobs=1   one job after the other, each at the app's `threads`
defaults:
  - joblib

n_jobs: 2
