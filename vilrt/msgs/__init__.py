"""Messages: the topic table, record dtypes, the enums that appear in records, their JSON schemas."""
