"""The only code that talks to a VLM provider (backends arrive in a later issue)."""
