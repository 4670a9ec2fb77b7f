"""Scripted ALOHA demonstrations: the scripts (`policies`), the recorder (`recorder`), its command (`cli`)."""
