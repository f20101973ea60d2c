<?xml version="1.0" encoding="iso-8859-1"?>
<!-- The rate loop of da Cunha, "Benchmark: Quadrotor Attitude Control" (ARCH 2015), written for quadid's
     tests as a SpaceEx network: rotation dynamics (eq. 9, the correct signs), the rate controller
     (eqs. 15-16), three McCormick relaxations of the couplings on [-1, 1]^2 (eqs. 13-14, MC1) and the
     clock monitor of Fig. 10. Table 1: K_I = (3.6144e-3, 3.6507e-3, 7.7472e-3); with the poles
     20 (-sqrt2/2 +- i sqrt2/2), J = K_I / 400 and K_f = 20 sqrt(2) J (Table 1's 2.5558e-4, 2.5814e-4,
     5.4781e-4, written here at full precision). -->
<sspaceex xmlns="http://www-verimag.imag.fr/xml-namespaces/sspaceex" version="0.2" math="SpaceEx">
  <component id="rotation">
    <param name="p" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="q" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="r" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="tau_phi" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="tau_theta" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="tau_psi" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="B1" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="B2" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="B3" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="Jx" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="Jy" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="Jz" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <location id="1" name="fly">
      <flow>p' == (Jy - Jz)/Jx*B1 + tau_phi/Jx &amp; q' == (Jz - Jx)/Jy*B2 + tau_theta/Jy &amp; r' == (Jx - Jy)/Jz*B3 + tau_psi/Jz</flow>
    </location>
  </component>
  <component id="rate_controller">
    <param name="p" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="q" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="r" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="p_I" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="q_I" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="r_I" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="tau_phi" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="tau_theta" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="tau_psi" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="KIp" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="KIq" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="KIr" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="Kfp" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="Kfq" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="Kfr" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <location id="1" name="control">
      <invariant>tau_phi == -KIp*p_I - Kfp*p &amp; tau_theta == -KIq*q_I - Kfq*q &amp; tau_psi == -KIr*r_I - Kfr*r</invariant>
      <flow>p_I' == p &amp; q_I' == q &amp; r_I' == r</flow>
    </location>
  </component>
  <component id="mccormick">
    <param name="x" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="y" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="false" />
    <param name="B" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="xL" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="xU" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="yL" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="yU" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <location id="1" name="envelope">
      <invariant>xL &lt;= x &lt;= xU &amp; yL &lt;= y &lt;= yU &amp; B &gt;= xL*y + yL*x - xL*yL &amp; B &gt;= xU*y + yU*x - xU*yU &amp; B &lt;= xU*y + yL*x - xU*yL &amp; B &lt;= xL*y + yU*x - xL*yU</invariant>
    </location>
  </component>
  <component id="monitor">
    <param name="t" type="real" local="false" d1="1" d2="1" dynamics="any" />
    <param name="T" type="real" local="false" d1="1" d2="1" dynamics="const" />
    <param name="period" type="label" local="true" />
    <location id="1" name="run">
      <invariant>t &lt;= T</invariant>
      <flow>t' == 1</flow>
    </location>
    <transition source="1" target="1">
      <label>period</label>
      <guard>t &gt;= T</guard>
      <assignment>t := t - T</assignment>
    </transition>
  </component>
  <component id="rate_loop_mc1">
    <param name="p" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="q" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="r" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="p_I" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="q_I" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="r_I" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="tau_phi" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="tau_theta" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="tau_psi" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="B1" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="B2" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="B3" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <param name="t" type="real" local="false" d1="1" d2="1" dynamics="any" controlled="true" />
    <bind component="rotation" as="rot">
      <map key="p">p</map>
      <map key="q">q</map>
      <map key="r">r</map>
      <map key="tau_phi">tau_phi</map>
      <map key="tau_theta">tau_theta</map>
      <map key="tau_psi">tau_psi</map>
      <map key="B1">B1</map>
      <map key="B2">B2</map>
      <map key="B3">B3</map>
      <map key="Jx">9.036e-06</map>
      <map key="Jy">9.1268e-06</map>
      <map key="Jz">1.9368e-05</map>
    </bind>
    <bind component="rate_controller" as="ctl">
      <map key="p">p</map>
      <map key="q">q</map>
      <map key="r">r</map>
      <map key="p_I">p_I</map>
      <map key="q_I">q_I</map>
      <map key="r_I">r_I</map>
      <map key="tau_phi">tau_phi</map>
      <map key="tau_theta">tau_theta</map>
      <map key="tau_psi">tau_psi</map>
      <map key="KIp">0.0036144000000000003</map>
      <map key="KIq">0.0036507200000000005</map>
      <map key="KIr">0.007747200000000002</map>
      <map key="Kfp">0.00025557667499206575</map>
      <map key="Kfq">0.0002581448868213353</map>
      <map key="Kfr">0.0005478097655208422</map>
    </bind>
    <bind component="mccormick" as="mc1">
      <map key="x">q</map>
      <map key="y">r</map>
      <map key="B">B1</map>
      <map key="xL">-1</map>
      <map key="xU">1</map>
      <map key="yL">-1</map>
      <map key="yU">1</map>
    </bind>
    <bind component="mccormick" as="mc2">
      <map key="x">p</map>
      <map key="y">r</map>
      <map key="B">B2</map>
      <map key="xL">-1</map>
      <map key="xU">1</map>
      <map key="yL">-1</map>
      <map key="yU">1</map>
    </bind>
    <bind component="mccormick" as="mc3">
      <map key="x">p</map>
      <map key="y">q</map>
      <map key="B">B3</map>
      <map key="xL">-1</map>
      <map key="xU">1</map>
      <map key="yL">-1</map>
      <map key="yU">1</map>
    </bind>
    <bind component="monitor" as="mon">
      <map key="t">t</map>
      <map key="T">1</map>
    </bind>
  </component>
</sspaceex>
