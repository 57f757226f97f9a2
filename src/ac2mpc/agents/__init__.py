"""PPO agents: training recipes, training, policies on disk, trained policies as controllers."""
