"""The paper's studies: workflows, statistics, verdicts."""
