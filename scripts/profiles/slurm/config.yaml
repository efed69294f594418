# Snakemake 7 profile: every stage job is one sbatch job. Used as
#   scripts/phenopod run SCANS... --out RESULTS --profile scripts/profiles/slurm
# Snakemake runs in RESULTS (--directory), so the job logs land in RESULTS/logs/slurm-<id>.out.
# RESULTS, the scans and build/bin (or $PHENOPOD_BIN) must be on a filesystem every node sees.
# Each job's -c/--mem/--time come from its rule (RESOURCES in scripts/workflow/Snakefile).
cluster: "sbatch --parsable --job-name=phenopod-{rule}-{wildcards.scan} -c {threads} --mem={resources.mem_mb} --time={resources.runtime} -o logs/slurm-%j.out"
# Job state from Slurm, so a job Slurm kills (time or memory limit, node failure, scancel) is
# reported failed instead of waited on forever. Inline, because a script path here would be
# resolved against the working directory. Snakemake appends the job id ($0 below); a job that
# scontrol (which keeps finished jobs for MinJobAge, 300 s by default) and sacct no longer
# know is "success", and Snakemake's own output check decides.
cluster-status: >-
  sh -c 'j=${0%%;*}; s=$(scontrol -o show job "$j" 2>/dev/null | sed -n "s/.*JobState=\([A-Z_]*\).*/\1/p");
  [ -n "$s" ] || s=$(sacct -n -X -P -j "$j" -o State 2>/dev/null | head -1);
  case "${s%%[ +]*}" in ""|COMPLETED) echo success;;
  PENDING|CONFIGURING|RUNNING|COMPLETING|SUSPENDED|REQUEUED|RESIZING|STAGE_OUT) echo running;;
  *) echo failed;; esac'
cluster-cancel: scancel
jobs: 50                   # at most this many jobs queued or running at once
latency-wait: 60           # seconds to wait for a job's outputs to appear on a shared filesystem
restart-times: 0           # a failed stage is reported in failures.csv, not retried
keep-going: true
max-jobs-per-second: 5
max-status-checks-per-second: 2
default-resources:         # only for rules that declare nothing (the stage rules all do)
  - mem_mb=1000
  - runtime=30
