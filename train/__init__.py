"""solostep command-line tools: ``solostep walk`` (and ``python -m train.walk``)."""
