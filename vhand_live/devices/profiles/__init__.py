"""Built-in HID glove profiles (TOML files; see vhand_live.devices.hid)."""
