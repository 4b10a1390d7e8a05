# The workflow's default profile (snakemake reads profiles/default/ beside the Snakefile).
# A run killed outright (SIGKILL, power loss) leaves jobs marked incomplete: the next plain
# `snakemake -j 2` redoes them instead of refusing ("Incomplete files"). The lock such a run
# leaves is removed by the Snakefile when its process is gone (ehd_pipeline/workflow/_resume.py).
rerun-incomplete: true
