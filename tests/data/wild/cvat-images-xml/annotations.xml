<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta>
    <project>
      <id>7</id>
      <name>landmarks</name>
      <labels>
        <label><name>sign</name><color>#fa3253</color><type>any</type><attributes></attributes></label>
        <label><name>raccoon</name><color>#33ddff</color><type>any</type><attributes></attributes></label>
        <label><name>door</name><color>#b83df5</color><type>any</type><attributes></attributes></label>
      </labels>
    </project>
    <dumped>2024-05-01 10:00:00.000000+00:00</dumped>
  </meta>
  <image id="0" name="img_0.jpg" subset="Train" task_id="3" width="80" height="88">
    <box label="raccoon" source="manual" occluded="0" xtl="10.50" ytl="8.00" xbr="60.25" ybr="70.00" z_order="0">
      <attribute name="color">grey</attribute>
    </box>
    <polygon label="sign" source="manual" occluded="1" points="5.00,5.00;20.00,4.00;22.00,18.00;6.00,19.50" z_order="0">
    </polygon>
    <tag label="raccoon" source="manual"></tag>
  </image>
  <image id="1" name="img_1.jpg" subset="Train" task_id="3" width="100" height="60">
    <box label="sign" source="manual" occluded="1" xtl="30" ytl="20" xbr="70" ybr="55" z_order="1"></box>
    <polyline label="raccoon" source="manual" occluded="0" points="2.0,3.0;40.0,50.0;12.5,58.0" z_order="0"></polyline>
  </image>
  <image id="2" name="img_2.jpg" subset="Validation" task_id="3" width="96" height="72">
    <box label="raccoon" source="manual" occluded="0" xtl="0" ytl="0" xbr="96" ybr="72" z_order="0">
      <attribute name="truncated">true</attribute>
    </box>
  </image>
</annotations>
