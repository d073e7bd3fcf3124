// Starts Swagger UI on /docs. A file rather than the inline script FastAPI's page has, so that
// the page's Content-Security-Policy allows scripts of this service only (gpdmp.service.headers).
// The OpenAPI document declares the bearer scheme: "Authorize" takes a token for "Try it out".
window.ui = SwaggerUIBundle({
  url: document.body.dataset.openapi,
  dom_id: "#swagger-ui",
  layout: "BaseLayout",
  deepLinking: true,
  showExtensions: true,        // each operation's x-required-scope
  showCommonExtensions: true,
  validatorUrl: null,          // the default loads a badge from validator.swagger.io
  presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
});
