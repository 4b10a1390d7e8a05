# The workflow on a SLURM cluster: `snakemake --profile profiles/slurm` (see the README,
# "On a cluster"). Tested on a one-node SLURM cluster started from Debian's packages
# (tests/workflow/test_slurm.py). Each run of an experiment is one SLURM job.
executor: slurm
jobs: 100
keep-going: true
# a killed workflow resumes with the same command (as in profiles/default)
rerun-incomplete: true
# job states from squeue: works without SLURM's accounting database (slurmdbd), which sacct
# needs; keep the cluster's MinJobAge >= a few minutes (its default 300 s is fine)
slurm-status-command: squeue
slurm-init-seconds-before-status-checks: 2
# per-job resources: set slurm_partition to a partition of your cluster
default-resources:
  slurm_partition: standard
  runtime: 30          # minutes
  mem_mb: 2000
  cpus_per_task: 1
