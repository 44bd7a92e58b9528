"""The only code that talks to a VLM provider: backends (Gemini, OpenAI-compatible, replay),
the answer cache, rate limits, the retry loop and cost accounting."""
