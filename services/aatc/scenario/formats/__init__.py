"""Readers and writers of the formats people's airspace and traffic data come in.

Pure functions over text or bytes: no files, no printing (the command line in
``aatc.commands.formats`` does that).  ``docs/data.md`` lists what each one
reads and what it leaves out.
"""
