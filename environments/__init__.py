"""The environments the search explores, behind ``m2core.environment.Environment``: the
virtual phone (``phone``, with its virtual ADB device ``phone.adbd``) and a real phone or
emulator over ADB (``adb``); ``devices`` reads a pool's device specs."""
