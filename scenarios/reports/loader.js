// Unpacks the inlined plotly.js, then starts the page (rvm1.scenarios.reports.page).
(async function () {
  if (typeof DecompressionStream === 'undefined') {
    document.getElementById('unsupported').hidden = false;
    return;
  }
  const packed = atob(document.getElementById('plotly-gz').textContent);
  const bytes = new Uint8Array(packed.length);
  for (let i = 0; i < packed.length; i++) bytes[i] = packed.charCodeAt(i);
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('gzip'));
  const library = document.createElement('script');
  library.textContent = await new Response(stream).text();
  document.head.appendChild(library);
  rvm1Main();
})();
