# Snakemake profile for a Slurm cluster (Snakemake 7.21's own --slurm executor): every stage a Slurm job
# with the threads, memory and time of workflows/resources.tsv for the scale, each job writing a record of
# its own that the merge rule folds into the index.
#   snakemake --snakefile workflows/Snakefile --profile workflows/profiles/slurm --config scale=paper seeds="1 2 3"
# A site's partition and account go on the command line or in a copy of this file:
#   --default-resources slurm_partition=NAME slurm_account=NAME
slurm: true
jobs: 100
# With --slurm the Snakefile writes the index through per-job records (index_mode=records) and merges
# them in one process: SQLite on a shared file system is never written by two hosts.
# A killed, pre-empted or timed-out job is submitted again and resumes from its rolling checkpoint.
retries: 3
# make's rule: redo a stage when its stamp or its input is newer than its output, nothing else (the thread
# count in the command may change from run to run without changing a bit of the results).
rerun-triggers: mtime
# Shared file systems show a finished job's output late.
latency-wait: 60
# Job states from sacct (or scontrol where accounting is off), every 10 s.
max-status-checks-per-second: 0.1
printshellcmds: true
