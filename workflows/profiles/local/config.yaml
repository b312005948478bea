# Snakemake profile for one machine: as many cores as it has, the index written directly by each stage
# (as pipeline.mk does).
#   snakemake --snakefile workflows/Snakefile --profile workflows/profiles/local --config scale=demo seed=1
# Snakemake caps a rule's threads at --cores and starts a job only while the threads of the running ones
# leave room for it, so jobs x threads never exceed the cores.
cores: all
rerun-triggers: mtime
printshellcmds: true
