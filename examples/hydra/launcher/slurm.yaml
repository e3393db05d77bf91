# A Slurm cluster through submitit (hydra-submitit-launcher): one Slurm job per job of the sweep,
# its logs in <sweep dir>/.submitit/<job id>/. Set the partition (and account) of your cluster:
#   python examples/dadp/dadp.py -m hydra/launcher=slurm hydra.launcher.partition=gpu preset=paper ...
# A preempted or timed-out job is requeued (max_num_timeout times) and resumes from its stage
# checkpoints in the same run folder; finished stages are not redone. To see what would be
# submitted, the same command without -m and with Hydra's --cfg (Hydra refuses --cfg with -m):
#   python examples/dadp/dadp.py hydra/launcher=slurm hydra.launcher.partition=gpu --cfg hydra -p hydra.launcher
defaults:
  - submitit_slurm

partition: null       # the cluster's default partition
account: null
gpus_per_node: 1      # the paper preset trains on one GPU per job
tasks_per_node: 1
cpus_per_task: 8      # the job's torch threads too (the apps' threads: null reads SLURM_CPUS_PER_TASK)
mem_gb: 64            # the largest D4RL files (4M-step Maze2D Large) and the replay buffer
timeout_min: 1440     # 24 h; longer runs are requeued and resume
signal_delay_s: 120   # SIGUSR2 this long before the time limit: submitit requeues the job
max_num_timeout: 3
# Commands run in the job before Python starts (sbatch lines), e.g. the cluster's modules and
# the environment this package is installed in:
# setup:
#   - module load cuda/12.8
#   - source ~/venvs/torchrl_dadp/bin/activate
setup: null
