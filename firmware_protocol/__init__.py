"""Wire protocol of the LED controller: framing and messages, pure encode/decode."""
