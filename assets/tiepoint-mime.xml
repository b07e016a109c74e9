<?xml version="1.0" encoding="UTF-8"?>
<!-- The point-cloud files tiepoint opens that shared-mime-info does not know (Debian 12's
     2.2 has pcap but not these); installed to /usr/share/mime/packages by the .deb, so
     the desktop entry's MimeType lets file managers open them with tiepoint. -->
<mime-info xmlns="http://www.freedesktop.org/standards/shared-mime-info">
  <mime-type type="application/vnd.las">
    <comment>LAS point cloud</comment>
    <glob pattern="*.las"/>
  </mime-type>
  <mime-type type="application/vnd.laszip">
    <comment>LAZ compressed point cloud</comment>
    <glob pattern="*.laz"/>
  </mime-type>
  <mime-type type="application/x-pcapng">
    <comment>pcapng network capture</comment>
    <magic>
      <match type="big32" value="0x0a0d0d0a" offset="0"/>
    </magic>
    <glob pattern="*.pcapng"/>
  </mime-type>
</mime-info>
