<?xml version="1.0"?>
<!--
  rssiloc MAVLink dialect. Other tools generate their code from this file, so the field list of RSSI_SCAN is a
  contract: never reorder or retype its fields; new fields go in an <extensions/> block at the end.
  common.xml (and the standard.xml / minimal.xml it includes) is taken from the installed pymavlink at generation
  time and placed beside this file; both ends of a link must use the identical XML (CRC_EXTRA).
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>51</dialect>
  <messages>
    <message id="51000" name="RSSI_SCAN">
      <description>One RSSI scan of up to 8 receiver channels, as reported by the onboard RF sensor (the maximum over a
        1 s window). The scan carries the vehicle position at time_usec, or lat = lon = INT32_MAX when the sensor has no
        position of its own, in which case the receiver interpolates it from GLOBAL_POSITION_INT.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (UNIX epoch time) of the scan.</field>
      <field type="int32_t" name="lat" units="degE7">Latitude (WGS84), INT32_MAX if the scan carries no position.</field>
      <field type="int32_t" name="lon" units="degE7">Longitude (WGS84), INT32_MAX if the scan carries no position.</field>
      <field type="int32_t" name="alt" units="mm">Altitude (MSL).</field>
      <field type="int32_t" name="relative_alt" units="mm">Altitude above home.</field>
      <field type="int16_t[8]" name="rssi" units="dBm" multiplier="1E-2">RSSI per channel (index = channel) in centi-dBm (dBm * 100: -7150 is -71.50 dBm); INT16_MAX = no reading.</field>
    </message>
  </messages>
</mavlink>
