"""PPO for the workers: pure update functions (`update`), collecting a rollout (`rollout`), the
training loop (`train`) and a variant that collects the next rollout while it learns (`overlapped`)."""
