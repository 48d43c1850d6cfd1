# No curriculum: episodes start from the task's initial-state distribution.
enabled: false
