"""The manager: Double DQN over macro-steps (`ddqn`), its curiosity reward (`curiosity`), which
macro-steps it may pick (`masks`) and planning over what the run discovered (`planning`)."""
