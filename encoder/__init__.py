"""The encoder: client sessions, frame scheduling, reordering, H.264, streaming (never imports torch)."""
