"""The closed loop (`vlc-loop`): the critic keeps learning from the actors' own episodes.

ring.py     the episodes the server publishes, kept per caption (bounded), as training records
batches.py  training batches that mix the offline data with the on-policy episodes
rounds.py   one round: fine-tune, measure, gate, publish
main.py     the long-running process (options: vlc_trainer.loop_cli)
"""
