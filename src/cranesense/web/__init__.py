"""The live control-room page: a card per crane and rolling plots, pushed as server-sent events."""
